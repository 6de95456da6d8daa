"""Which code made a run: written into every new run's config.json (results.write_config).

`source_sha256` hashes the installed package's own files (every .py and the presets), so it needs
no git and tells two code versions apart wherever the package came from. In a checkout, the git
commit and whether the tree differed from it are added. The CPU is recorded because XLA's
floating-point paths differ between processors: the same code on another CPU gives other bits.
Its model name is not enough for that (a cloud VM shows 'AMD EPYC' for several generations), so
the vendor, family, model, stepping and a hash of the feature flags are kept too, which is what
XLA chooses its kernels by. Stdlib only.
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


@functools.cache
def cpu_kind() -> dict[str, str]:
    """{'cpu_id': 'AuthenticAMD family 25 model 17 stepping 1', 'cpu_features': 16 hex of the
    SHA-256 of the id and the sorted flags}, from the first processor of /proc/cpuinfo; {} where
    there is none (not Linux)."""
    try:
        return parse_cpuinfo(Path("/proc/cpuinfo").read_text())
    except OSError:
        return {}


def parse_cpuinfo(text: str) -> dict[str, str]:
    """cpu_kind's reading of a /proc/cpuinfo text (its first processor)."""
    first = text.strip().split("\n\n")[0]
    fields = {k.strip(): v.strip() for k, _, v in (line.partition(":") for line in
                                                    first.splitlines())}
    ident = " ".join([fields.get("vendor_id", "?"), *(f"{k.removeprefix('cpu ')} {fields[k]}"
                                                       for k in ("cpu family", "model", "stepping")
                                                       if k in fields)])
    flags = " ".join(sorted((fields.get("flags") or fields.get("Features") or "").split()))
    if not flags:
        return {}
    digest = hashlib.sha256(f"{ident}\n{flags}".encode()).hexdigest()[:16]
    return {"cpu_id": ident, "cpu_features": digest}


def provenance() -> dict[str, Any]:
    out: dict[str, Any] = {"source_sha256": source_sha256(), "cpu": cpu_model(), **cpu_kind(),
                           "python": platform.python_version()}
    if (git := git_state()) is not None:
        out["git"] = git
    return out


def _recorded(info: dict[str, Any], key: str) -> str | None:
    prov = info.get("provenance")
    return prov[key] if isinstance(prov, dict) and isinstance(prov.get(key), str) else None


def cpu_features(info: dict[str, Any]) -> str | None:
    """The kind of CPU a run's config.json (or one resume's record) names, or None for one written
    before the features were recorded."""
    return _recorded(info, "cpu_features")


def code_id(info: dict[str, Any]) -> str | None:
    """The code version a run's config.json names (its source hash), or None for a run written
    before provenance was recorded."""
    return _recorded(info, "source_sha256")
