"""MkDocs hooks (mkdocs.yml `hooks:`): the command line reference, docs/cli.md, written at build
time from the same dataclasses `ermrl <command>` parses its flags from (each command's --help),
so the reference is never written twice and cannot fall behind the flags."""

from __future__ import annotations

import os
import subprocess
import sys

from mkdocs.config.defaults import MkDocsConfig
from mkdocs.structure.files import File, Files

COMMANDS = ("train", "resume", "evaluate", "sweep", "report")
WIDTH = "100"  # --help wraps to the terminal; a fixed width makes the page the same every build


def _help(*args: str) -> str:
    env = {**os.environ, "COLUMNS": WIDTH, "NO_COLOR": "1", "TERM": "dumb"}
    out = subprocess.run([sys.executable, "-m", "ermrl.cli", *args], capture_output=True,
                         text=True, env=env, check=True, timeout=120)
    return out.stdout.rstrip()


def cli_reference() -> str:
    parts = ["# Command line reference", "",
             "Each command's `--help`, as `ermrl` prints it (this page is generated from the",
             "same settings dataclasses when the site is built). `ermrl train` flags are",
             "`RunConfig`'s fields ([Python API](api.md#ermrl.RunConfig)); a kind from your own",
             "package adds its settings group ([extending](extending.md)).", "",
             "```text", _help("--help"), "```"]
    for cmd in COMMANDS:
        parts += ["", f"## ermrl {cmd}", "", "```text", _help(cmd, "--help"), "```"]
    return "\n".join(parts) + "\n"


def on_files(files: Files, config: MkDocsConfig) -> Files:
    files.append(File.generated(config, "cli.md", content=cli_reference()))
    return files
