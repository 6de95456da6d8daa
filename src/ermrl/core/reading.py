"""Reading the files ermrl did not just write (a run, sweep or results folder's config.json,
sweep.json, analysis.json, CSV logs): regular files only, each within a size limit. A FIFO named
config.json would make a command wait forever, and a link to /dev/zero read until memory runs
out; both are refused here in one line instead, before a byte is read.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from ermrl.core.errors import RunDirError

JSON_LIMIT = 64 * 2**20  # a sweep.json of 100,000 runs is about 15 MB
CSV_LIMIT = 512 * 2**20  # a 1M-step run's logs are about 1 MB


def regular_size(path: Path) -> int | None:
    """The size of a regular file (through links), None for anything else or nothing."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    return st.st_size if stat.S_ISREG(st.st_mode) else None


def read_bytes(path: Path, limit: int = JSON_LIMIT) -> bytes:
    """The whole file, if it is a regular file of at most `limit` bytes; else one line."""
    size = regular_size(path)
    if size is None:
        raise RunDirError(f"'{path}' is not a regular file (a FIFO, a device, a folder or "
                          "missing); ermrl reads run folders' files only when they are plain files")
    if size > limit:
        raise RunDirError(f"'{path}' is {size / 2**20:.0f} MiB, more than the {limit / 2**20:.0f} "
                          "MiB such a file can be; it is not ermrl's")
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    with os.fdopen(fd, "rb") as f:
        data = f.read(limit + 1)  # the file may have grown since the stat
    if len(data) > limit:
        raise RunDirError(f"'{path}' grew past {limit / 2**20:.0f} MiB while it was read")
    return data


def read_text(path: Path, limit: int = JSON_LIMIT) -> str:
    return read_bytes(path, limit).decode()
