"""Atomic file writes, for everything a run, a sweep or a report writes whole (config.json, DONE,
checkpoints, policies, manifests, report files): a reader sees the old file or the new one, never
half of one, and a crash leaves no partial file under the real name.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """A temporary file beside the target, fsync, rename, then fsync of the folder so that the
    rename itself survives a power cut. mkstemp creates the file 0600; it gets the mode an
    ordinary open() would give it (0666 less the umask), so a shared results folder stays
    readable where the user's umask says so."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    with contextlib.suppress(OSError):  # not every file system lets a folder be opened
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
