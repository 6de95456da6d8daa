"""Which code made a run: written into every new run's config.json (results.write_config).

`source_sha256` hashes the installed package's own files (every .py and the presets), so it needs
no git and tells two code versions apart wherever the package came from. In a checkout, the git
commit and whether the tree differed from it are added. The CPU model is recorded because XLA's
floating-point paths differ between processors: the same code on another CPU gives other bits.
Stdlib only.
"""

from __future__ import annotations

import functools
import hashlib
import platform
import subprocess
from pathlib import Path
from typing import Any

PACKAGE = Path(__file__).resolve().parent.parent  # the whole ermrl package, not core/
SOURCE_SUFFIXES = (".py", ".toml", ".csv")


@functools.cache
def source_sha256(root: Path = PACKAGE) -> str:
    """SHA-256 over (relative path, bytes) of the package's source files, in path order."""
    h = hashlib.sha256()
    for f in sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in SOURCE_SUFFIXES
                    and "__pycache__" not in p.parts):
        h.update(f.relative_to(root).as_posix().encode() + b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(PACKAGE), *args], capture_output=True, text=True,
                             timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


@functools.cache
def git_state() -> dict[str, Any] | None:
    """{'commit', 'dirty'} when the package runs from a git checkout (an editable install), else
    None. 'dirty' counts changes to tracked files and untracked files under src/ only: a run's
    own output folder in the checkout does not make the code dirty."""
    top = _git("rev-parse", "--show-toplevel")
    if not top or not PACKAGE.is_relative_to(Path(top).resolve()):
        return None
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=all", "--", str(PACKAGE))
    if commit is None or status is None:
        return None
    return {"commit": commit, "dirty": bool(status)}


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def provenance() -> dict[str, Any]:
    out: dict[str, Any] = {"source_sha256": source_sha256(), "cpu": cpu_model(),
                           "python": platform.python_version()}
    if (git := git_state()) is not None:
        out["git"] = git
    return out


def code_id(info: dict[str, Any]) -> str | None:
    """The code version a run's config.json names (its source hash), or None for a run written
    before provenance was recorded."""
    prov = info.get("provenance")
    if isinstance(prov, dict) and isinstance(prov.get("source_sha256"), str):
        return prov["source_sha256"]
    return None
