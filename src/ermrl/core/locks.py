"""One writer per run folder and one sweep per sweep folder, on one machine or across several.

`RunLock` holds an exclusive flock on <folder>/LOCK, and the file's text names the holder. The OS
drops a flock when its process dies, so on one machine a killed holder's LOCK is simply taken
over. A folder shared between machines is where this stops being enough: flock on NFS depends on
the server, and where it does not exclude another host, only the text says the folder is taken,
with a pid this host cannot check. So the holder renews a lease while it works, by touching the
file's mtime every LEASE_SECONDS, and a LOCK from another host not renewed for STALE_LEASES
leases is abandoned: its host died, or lost the folder, without releasing it.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import socket
import sys
import threading
import time
from pathlib import Path

from ermrl.core import reading
from ermrl.core.errors import RunDirError
from ermrl.core.folder import Folder

LOCK = "LOCK"
# What a LOCK file says of its holder: written by RunLock, read by holder().
LOCK_TEXT = "ermrl pid {pid} on {host} since {since}\n"
LOCK_HOLDER = re.compile(r"ermrl pid (\d+) on (\S+) since ")
LEASE_SECONDS = 30.0  # read at each renewal, so a test can shorten it
STALE_LEASES = 4  # a missed renewal or two (a loaded machine, a slow mount) is not death


def stale_after() -> float:
    return STALE_LEASES * LEASE_SECONDS


def _ago(seconds: float) -> str:
    for unit, size in (("d", 86400), ("h", 3600), ("m", 60)):
        if seconds >= 2 * size:
            return f"{seconds // size:.0f}{unit}"
    return f"{seconds:.0f}s"


def _stale_holder(text: str, mtime: float) -> str | None:
    """'ermrl pid N on HOST, last renewed Xm ago' when `text` names another host whose lease ran
    out, else None. A LOCK of this host is judged by its pid or its flock, never by its age."""
    m = LOCK_HOLDER.match(text)
    if m is None or m[2] == socket.gethostname():
        return None
    age = time.time() - mtime
    return f"ermrl pid {m[1]} on {m[2]}, last renewed {_ago(age)} ago" if age > stale_after() \
        else None


def _names_another_host(text: str) -> bool:
    return bool((m := LOCK_HOLDER.match(text)) and m[2] != socket.gethostname())


class RunLock:
    """An exclusive flock on <folder>/LOCK, its text naming the holder, its mtime renewed every
    LEASE_SECONDS by a daemon thread from acquire to release."""

    def __init__(self, run_dir: Path | Folder, what: str = "written") -> None:
        # A Folder keeps the walk from its root (a sweep's _sweep/ must not be a link); a Path
        # is a root the user named.
        self.folder = run_dir if isinstance(run_dir, Folder) else Folder(Path(run_dir))
        self.run_dir, self.fd, self.what = self.folder.path, -1, what
        self._stop = threading.Event()
        self._renewer: threading.Thread | None = None

    def acquire(self) -> RunLock:
        folder = self.folder
        # A few tries: the file may be released (unlinked) or replaced between our open and our
        # flock, and a lock won on a file no longer at LOCK excludes no one.
        for _ in range(5):
            fd = folder.open_lock(LOCK)
            try:
                if self._claim(fd, folder):
                    self._hold(fd)
                    return self
            except BaseException:
                os.close(fd)
                raise
            os.close(fd)
        raise RunDirError(f"'{self.run_dir}' has a LOCK that keeps changing hands; try again")

    def _claim(self, fd: int, folder: Folder) -> bool:
        """Whether `fd`, open on the folder's LOCK, is now ours to write; raises where another
        holds it."""
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            locked = True
        except BlockingIOError:
            locked = False
        text = os.pread(fd, 200, 0).decode(errors="replace").strip()
        st = os.fstat(fd)
        if not folder.same_file(LOCK, fd):
            return False
        stale = _stale_holder(text, st.st_mtime)
        if stale is None:
            # Our flock excludes this host's processes; one from another host holds the folder
            # by its text alone, for as long as it renews its lease.
            if locked and not _names_another_host(text):
                return True
            lease = f" (renewed {_ago(time.time() - st.st_mtime)} ago; taken over once not " \
                f"renewed for {_ago(stale_after())})" if _names_another_host(text) else ""
            raise RunDirError(f"'{self.run_dir}' is being {self.what} by "
                              f"{text or 'another process'}{lease}; wait for it to finish or stop "
                              "it first")
        print(f"ermrl: taking over a stale lock on {self.run_dir}: {stale}", file=sys.stderr)
        if locked:
            return True
        # Its dead host's flock may outlive it on the server (NFS keeps a lost client's locks):
        # a new file, which that lock does not cover.
        folder.remove(LOCK)
        return False

    def _hold(self, fd: int) -> None:
        os.ftruncate(fd, 0)
        stamp = time.strftime("%Y-%m-%d %H:%M:%S")
        os.pwrite(fd, LOCK_TEXT.format(pid=os.getpid(), host=socket.gethostname(),
                                       since=stamp).encode(), 0)
        self.fd = fd
        self._stop.clear()
        self._renewer = threading.Thread(target=self._renew, args=(fd,), daemon=True,
                                         name=f"ermrl-lease {self.run_dir}")
        self._renewer.start()

    def _renew(self, fd: int) -> None:
        while not self._stop.wait(LEASE_SECONDS):
            with contextlib.suppress(OSError):  # a lost mount: the run's own writes fail, and say so
                os.utime(fd)

    def release(self) -> None:
        if self.fd >= 0:
            self._stop.set()
            if self._renewer is not None:  # before the close: the fd's number could be reused
                self._renewer.join()
            folder = self.folder
            if folder.same_file(LOCK, self.fd):  # unless a takeover put another's there
                folder.remove(LOCK)
            os.close(self.fd)
            self.fd = -1


def holder(folder: Path) -> str | None:
    """Who holds `folder`'s LOCK now, as the lock file names them ('ermrl pid N on HOST since
    T'), or None. The file is read, never locked: a probe that took the lock could make a worker
    starting at that moment fail. A LOCK left by a killed process on this host names a pid that
    is gone and counts as free; one written on another host (a shared folder) counts as held
    while its lease is renewed, and free once it is stale."""
    path = Path(folder) / LOCK
    try:
        text = reading.read_bytes(path, 4096).decode(errors="replace").strip()
        mtime = path.stat().st_mtime
    except (OSError, RunDirError):  # none there, or not a file ermrl wrote
        return None
    if (m := LOCK_HOLDER.match(text)) and m[2] == socket.gethostname():
        try:
            os.kill(int(m[1]), 0)
        except ProcessLookupError:
            return None
        except PermissionError:  # alive, another user's
            pass
    elif _stale_holder(text, mtime) is not None:
        return None
    return text or None
