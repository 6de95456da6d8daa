"""JAX's persistent compilation cache for ermrl's runs: on unless the user says otherwise.

Every run is a process of its own (`ermrl train`, a sweep's worker, a Ray task), and each one
compiled its update, action and evaluation functions anew: a tiny TD3 run took 17.5 s from a
cold cache and 6.8 s from a warm one on this project's machine (docs/performance.md). JAX keys
an entry by the program, the XLA flags, JAX's and jaxlib's versions and the backend. The folder
adds this machine's CPU (its model and instruction-set flags), so that a home folder shared by a
cluster's unlike nodes never hands one CPU code compiled for another.

`ERMRL_COMPILE_CACHE`: the folder (default `$XDG_CACHE_HOME/ermrl/jax`, else
`~/.cache/ermrl/jax`), or `off`. A `JAX_COMPILATION_CACHE_DIR` of the user's own wins. The cache
is bounded (`MAX_BYTES`; JAX evicts the least recently used entries first, under a file lock
that also serialises runs side by side). A folder that cannot be written turns the cache off
with one line on stderr, as pip does with its own: a cache only saves time, so it never stops a
run. Stdlib only: it works through environment variables that JAX reads when it is imported.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import platform
import sys
from collections.abc import MutableMapping
from pathlib import Path

MAX_BYTES = 1 << 30
OFF = frozenset({"off", "0", "no", "false", "none"})


def machine_tag() -> str:
    """12 hex digits naming this machine's CPU: its model and instruction-set flags."""
    text = f"{platform.machine()} {platform.processor()}\n"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:  # the first processor's block is enough
                if not line.strip():
                    break
                if line.split(":", 1)[0].strip() in ("model name", "flags", "Features", "CPU part"):
                    text += line
    except OSError:  # not Linux: the architecture and processor name above
        pass
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def cache_folder(environ: MutableMapping[str, str]) -> Path | None:
    """Where this machine's entries go, or None when ERMRL_COMPILE_CACHE turns the cache off."""
    given = environ.get("ERMRL_COMPILE_CACHE", "").strip()
    if given.lower() in OFF:
        return None
    base = Path(given) if given else Path(
        environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ermrl" / "jax"
    return base / machine_tag()


def compile_cache_defaults(environ: MutableMapping[str, str] | None = None) -> Path | None:
    """Point JAX's persistent compilation cache at `cache_folder` (entries of any size and
    compile time, at most MAX_BYTES in all) unless the user set JAX_COMPILATION_CACHE_DIR.
    Returns the folder in use, or None. On os.environ it changes nothing once JAX is imported:
    JAX reads these variables at import."""
    env = os.environ if environ is None else environ
    if "JAX_COMPILATION_CACHE_DIR" in env:
        return Path(env["JAX_COMPILATION_CACHE_DIR"])
    if environ is None and "jax" in sys.modules:
        return None
    try:
        folder = cache_folder(env)
    except RuntimeError:  # no home folder to put it in
        return None
    if folder is None:
        return None
    if importlib.util.find_spec("filelock") is None:  # JAX's eviction needs it
        print("ermrl: compile cache off: the filelock package is missing "
              "(pip install filelock)", file=sys.stderr)
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if not os.access(folder, os.W_OK | os.X_OK):
            raise PermissionError("not writable")
    except OSError as e:
        print(f"ermrl: compile cache off: cannot write to {folder} ({e.strerror or e}); set "
              "ERMRL_COMPILE_CACHE to a folder of yours, or to 'off'", file=sys.stderr)
        env["ERMRL_COMPILE_CACHE"] = "off"  # said once: the workers started from here inherit it
        return None
    env["JAX_COMPILATION_CACHE_DIR"] = str(folder)
    env.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    env.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "-1")
    env.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(MAX_BYTES))
    return folder
