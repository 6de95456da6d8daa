"""JAX's persistent compilation cache for ermrl's runs: on unless the user says otherwise.

Every run is a process of its own (`ermrl train`, a sweep's worker, a Ray task), and each one
compiled its update, action and evaluation functions anew: a tiny TD3 run took 17.5 s from a
cold cache and 6.8 s from a warm one on this project's machine (docs/performance.md). JAX keys
an entry by the program, the XLA flags, JAX's and jaxlib's versions and the backend. The folder
adds this machine's CPU (its model and instruction-set flags), so that a home folder shared by a
cluster's unlike nodes never hands one CPU code compiled for another.

`ERMRL_COMPILE_CACHE`: the folder (`~` and relative paths allowed; default
`$XDG_CACHE_HOME/ermrl/jax`, else `~/.cache/ermrl/jax`), or `off`. A `JAX_COMPILATION_CACHE_DIR`
of the user's own wins. The cache is bounded (`MAX_BYTES`; JAX evicts the least recently used
entries first, under a file lock that also serialises runs side by side). A folder that cannot
be written turns the cache off with one line on stderr, as pip does with its own: a cache only
saves time, so it never stops a run. No JAX here (only filelock, the lock JAX takes): it works
through environment variables that JAX reads when it is imported.

JAX writes an entry in place and never writes a key again once its file exists, so a process
killed in the middle of a write leaves an entry that every later run fails to read, warns about
and compiles anew. `mend` removes such entries from ermrl's folder before JAX starts (see
compile_cache_defaults), so the next run writes them again.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import os
import platform
import sys
import time
import zlib
from collections.abc import Callable, MutableMapping
from pathlib import Path

from ermrl.core.folder import Folder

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
    # JAX expands no `~`, and a relative folder would be another one for a worker started in
    # another working folder (a Ray node's).
    base = Path(os.path.abspath(Path(given).expanduser())) if given else Path(
        environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ermrl" / "jax"
    return base / machine_tag()


def compile_cache_defaults(environ: MutableMapping[str, str] | None = None) -> Path | None:
    """Point JAX's persistent compilation cache at `cache_folder` (entries of any size and
    compile time, at most MAX_BYTES in all) unless the user set JAX_COMPILATION_CACHE_DIR, and
    `mend` it. A JAX_COMPILATION_CACHE_DIR of the user's own is left alone, entries and all: only
    the folder ermrl manages (set here, or by the ermrl process that started this one) is
    mended. Returns the folder in use, or None. On os.environ it changes nothing once JAX is
    imported: JAX reads these variables at import."""
    env = os.environ if environ is None else environ
    try:
        ours = cache_folder(env)
    except RuntimeError:  # no home folder to put it in
        ours = None
    if "JAX_COMPILATION_CACHE_DIR" in env:
        given = Path(env["JAX_COMPILATION_CACHE_DIR"])
        if given == ours and given.is_dir():
            _mend_if_locked(given, env)
        return given
    if ours is None or (environ is None and "jax" in sys.modules):
        return None
    if importlib.util.find_spec("filelock") is None:  # JAX's eviction needs it
        print("ermrl: compile cache off: the filelock package is missing "
              "(pip install filelock)", file=sys.stderr)
        return None
    try:
        Folder(ours).make()
        if not os.access(ours, os.W_OK | os.X_OK):
            raise PermissionError("not writable")
    except OSError as e:
        print(f"ermrl: compile cache off: cannot write to {ours} ({e.strerror or e}); set "
              "ERMRL_COMPILE_CACHE to a folder of yours, or to 'off'", file=sys.stderr)
        env["ERMRL_COMPILE_CACHE"] = "off"  # said once: the workers started from here inherit it
        return None
    env["JAX_COMPILATION_CACHE_DIR"] = str(ours)
    env.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    env.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "-1")
    env.setdefault("JAX_COMPILATION_CACHE_MAX_SIZE", str(MAX_BYTES))
    _mend_if_locked(ours, env)
    return ours


def _mend_if_locked(folder: Path, env: MutableMapping[str, str]) -> None:
    # Without eviction (a max size of -1) JAX takes no lock, so an entry being written beside us
    # would look cut short.
    if env.get("JAX_COMPILATION_CACHE_MAX_SIZE", "").strip() != "-1":
        mend(folder)


# -- Mending -----------------------------------------------------------------------------------
CACHE, ATIME = "-cache", "-atime"  # JAX's suffixes (jax/_src/lru_cache.py)
INDEX = "ermrl-checked.json"  # the entries found readable: name -> [size, mtime_ns]
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
LOCK_TIMEOUT = 10.0  # JAX's own wait for the same lock


def _zstd() -> Callable[[bytes], bytes] | None:
    """zstd's decompress where JAX would compress with it (Python 3.14's compression.zstd, or
    the zstandard package), else None."""
    try:
        return importlib.import_module("compression.zstd").decompress
    except ImportError:
        pass
    try:
        return importlib.import_module("zstandard").ZstdDecompressor().decompress
    except ImportError:
        return None


def _zlib_header(head: bytes) -> bool:
    return head[0] & 0x0F == 8 and head[0] >> 4 <= 7 and (head[0] << 8 | head[1]) % 31 == 0


def readable(path: Path) -> bool | None:
    """Whether the entry decompresses; None when it is in a format this process cannot read (a
    zstd entry without a zstd module, or one of no format we know), which is left alone."""
    with path.open("rb") as f:
        head = f.read(4)
        if len(head) < 4:  # no format's header: a write cut off at its start
            return False
        zstd = head == ZSTD_MAGIC
        decompress = _zstd() if zstd else zlib.decompress if _zlib_header(head) else None
        if decompress is None:  # not read further: it may be looked at on every start
            return None
        data = head + f.read()
    try:
        decompress(data)
    except Exception:  # zlib.error, zstd's ZstdError: cut short or garbled
        return False
    return True


def _read_index(folder: Path) -> dict[str, list[int]]:
    try:
        index = json.loads((folder / INDEX).read_text()).get("checked", {})
        return index if isinstance(index, dict) else {}
    except (OSError, ValueError, AttributeError):  # none yet, or damaged: check everything
        return {}


def mend(folder: Path) -> int:
    """Remove the entries of JAX's cache in `folder` that cannot be decompressed, with their
    -atime files, under the lock JAX takes for every read and write; give an entry without an
    -atime file one (JAX's eviction reads every entry's, and fails every later write without
    it). Entries once found good are remembered by name, size and mtime in INDEX, so that a full
    cache is not read again at every start. Says how many were removed in one line on stderr,
    nothing when none; returns that count. A cache only saves time: a lock not had in
    LOCK_TIMEOUT seconds, or a folder that cannot be read, skips the check until next time."""
    try:
        import filelock
    except ImportError:  # the cache is then off (compile_cache_defaults)
        return 0
    try:
        with filelock.FileLock(str(folder / ".lockfile"), timeout=LOCK_TIMEOUT):
            removed = _mend_locked(folder)
    except (filelock.Timeout, OSError):
        return 0
    if removed:
        what = "1 unreadable entry" if removed == 1 else f"{removed} unreadable entries"
        again = "it is" if removed == 1 else "they are"
        print(f"ermrl: compile cache: removed {what} from {folder}; {again} compiled and written "
              "anew", file=sys.stderr)
    return removed


def _mend_locked(folder: Path) -> int:
    index, names = _read_index(folder), set(os.listdir(folder))
    checked, removed = {}, 0
    for name in sorted(n for n in names if n.endswith(CACHE)):
        entry, atime = folder / name, folder / (name.removesuffix(CACHE) + ATIME)
        st = entry.stat()
        stamp = [st.st_size, st.st_mtime_ns]
        verdict = True if index.get(name) == stamp else readable(entry)
        if verdict is False:
            Folder(folder).remove(entry.name)
            Folder(folder).remove(atime.name)
            removed += 1
            continue
        if verdict:
            checked[name] = stamp
        if atime.name not in names:
            Folder(folder).write(atime.name, time.time_ns().to_bytes(8, "little"))
    if checked != index:
        Folder(folder).write(INDEX, (json.dumps({"format": 1, "checked": checked})
                                     + "\n").encode())
    return removed
