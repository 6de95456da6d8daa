"""Every write, truncation and removal inside a run, sweep or report folder goes through here.

A folder someone else made (a run folder a colleague sent, a results folder from a paper's
repository) may hold a symbolic link where ermrl writes: a LOCK linked to a file in the user's
home, a `states/` linked to another folder, an `eval.csv` hard-linked to a file elsewhere. So a
`Folder` is a root (the path the user named: it may itself be a link, to a scratch disk say,
because the user chose it) and the parts below it, and every operation opens the root, then each
part relative to its parent's descriptor with O_NOFOLLOW: a link anywhere below the root is
refused with one line naming it, never followed. A file cut or appended to in place must also be
a regular file with one name, since a second name (a hard link) would carry the write to a file
outside; a file replaced whole is renamed over, which never writes into the file it replaces.

What this guards against is a folder's contents as they were when the command started; another
process swapping paths while ermrl runs is outside the threat model (docs/reliability.md).
Reading goes through reading.py (regular files only, size limits).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
import shutil
import stat
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from ermrl.core.errors import RunDirError

_DIR = os.O_RDONLY | os.O_DIRECTORY


class UnsafePath(RunDirError):
    """A path below a folder's root that ermrl will not write through: a link, or not a regular
    file where one is written in place."""


def _refuse_link(path: Path) -> UnsafePath:
    return UnsafePath(f"'{path}' is a symbolic link; ermrl never writes through a link inside a "
                      "folder: replace the link with the real file or folder, then run again")


def _not_in_place(path: Path, st: os.stat_result) -> UnsafePath | None:
    why = ("is not a regular file" if not stat.S_ISREG(st.st_mode) else
           f"has {st.st_nlink} names (a hard link: writing it in place would change a file "
           "outside the folder)" if st.st_nlink > 1 else None)
    if why is None:
        return None
    return UnsafePath(f"'{path}' {why}; replace it with a plain copy "
                      "(cp --remove-destination) and run again")


def _parts(name: str) -> tuple[str, ...]:
    parts = tuple(p for p in name.split("/") if p not in ("", "."))
    if not parts or ".." in parts or name.startswith("/"):
        raise ValueError(f"{name!r} is not a name inside a folder")  # ermrl's own names only
    return parts


@dataclass(frozen=True)
class Folder:
    root: Path
    parts: tuple[str, ...] = ()

    @property
    def path(self) -> Path:
        return Path(self.root).joinpath(*self.parts)

    def __truediv__(self, name: str) -> Path:
        """The path of `name` inside, for reading and for messages (never for writing)."""
        return self.path / name

    def sub(self, name: str) -> Folder:
        return Folder(self.root, self.parts + _parts(name))

    # -- descriptors -------------------------------------------------------------------------
    def _open_part(self, fd: int, name: str, where: Path, create: bool) -> int:
        try:
            st = os.stat(name, dir_fd=fd, follow_symlinks=False)
        except FileNotFoundError:
            if not create:
                raise
            with contextlib.suppress(FileExistsError):
                os.mkdir(name, dir_fd=fd)
            st = os.stat(name, dir_fd=fd, follow_symlinks=False)
        if stat.S_ISLNK(st.st_mode):
            raise _refuse_link(where)
        if not stat.S_ISDIR(st.st_mode):
            raise UnsafePath(f"'{where}' is not a folder; move it away and run again")
        return os.open(name, _DIR | os.O_NOFOLLOW, dir_fd=fd)

    @contextlib.contextmanager
    def _fd(self, create: bool = False) -> Iterator[int]:
        """A descriptor of this folder, walked down from the root without following a link."""
        if create:
            Path(self.root).mkdir(parents=True, exist_ok=True)
        fd = os.open(self.root, _DIR)
        try:
            where = Path(self.root)
            for part in self.parts:
                where = where / part
                new = self._open_part(fd, part, where, create)
                os.close(fd)
                fd = new
            yield fd
        finally:
            os.close(fd)

    def _lstat(self, fd: int, name: str) -> os.stat_result | None:
        try:
            st = os.stat(name, dir_fd=fd, follow_symlinks=False)
        except FileNotFoundError:
            return None
        if stat.S_ISLNK(st.st_mode):
            raise _refuse_link(self / name)
        return st

    def _leaf(self, name: str) -> tuple[Folder, str]:
        *up, leaf = _parts(name)
        return (self.sub("/".join(up)) if up else self), leaf

    # -- questions ---------------------------------------------------------------------------
    def exists(self, name: str = "") -> bool:
        """Whether `name` (or, with no name, this folder) is there; a link on the way raises."""
        try:
            if not name:
                with self._fd():
                    return True
            where, leaf = self._leaf(name)
            with where._fd() as fd:
                return where._lstat(fd, leaf) is not None
        except (FileNotFoundError, NotADirectoryError):
            return False

    # -- writes ------------------------------------------------------------------------------
    def make(self) -> Folder:
        """This folder, made if missing (its parts never through a link)."""
        with self._fd(create=True):
            return self

    def write(self, name: str, data: bytes) -> None:
        """`name` replaced whole: a temporary file beside it (created, never opened through a
        link), fsync, rename over the old name, then fsync of the folder so that the rename
        survives a power cut. A reader sees the old file or the new one, never half of one."""
        where, leaf = self._leaf(name)
        with where._fd(create=True) as fd:
            where._lstat(fd, leaf)
            tmp = f".{leaf[:200]}.{secrets.token_hex(4)}.tmp"
            tfd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o666,
                          dir_fd=fd)  # 0666 less the umask, as open() gives
            try:
                with os.fdopen(tfd, "wb") as f:
                    f.write(data)
                    f.flush()
                    os.fsync(f.fileno())
                os.replace(tmp, leaf, src_dir_fd=fd, dst_dir_fd=fd)
            except BaseException:
                with contextlib.suppress(OSError):
                    os.unlink(tmp, dir_fd=fd)
                raise
            with contextlib.suppress(OSError):  # not every file system syncs a folder
                os.fsync(fd)

    def write_json(self, name: str, obj: Any) -> None:
        self.write(name, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())

    def _open_in_place(self, name: str, flags: int) -> int:
        """A descriptor on a regular file with one name, created if missing."""
        where, leaf = self._leaf(name)
        with where._fd(create=True) as fd:
            st = where._lstat(fd, leaf)
            if st is not None and (refusal := _not_in_place(where / leaf, st)):
                raise refusal  # before the open: opening a FIFO to write waits for a reader
            try:
                ffd = os.open(leaf, flags | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK, 0o666,
                              dir_fd=fd)
            except OSError as e:
                if e.errno == errno.ELOOP:
                    raise _refuse_link(where / leaf) from None
                raise
        if refusal := _not_in_place(where / leaf, os.fstat(ffd)):
            os.close(ffd)
            raise refusal
        return ffd

    def append(self, name: str, truncate_to: int | None = None) -> IO[str]:
        """`name` opened to append text, first cut back to `truncate_to` bytes if given."""
        fd = self._open_in_place(name, os.O_WRONLY | os.O_APPEND)
        try:
            if truncate_to is not None and truncate_to > os.fstat(fd).st_size:
                raise UnsafePath(f"'{self / name}' is shorter than the {truncate_to} bytes it "
                                 "should be cut back to; it changed since it was checked")
            if truncate_to is not None:
                os.ftruncate(fd, truncate_to)
            return os.fdopen(fd, "a", newline="", encoding="utf-8")
        except BaseException:
            os.close(fd)
            raise

    def open_lock(self, name: str) -> int:
        """A read-write descriptor for a lock file (locks.py writes its text through it)."""
        return self._open_in_place(name, os.O_RDWR)

    def remove(self, name: str) -> None:
        """`name` unlinked if there (a link there is refused, not removed: it was not ours)."""
        where, leaf = self._leaf(name)
        with contextlib.suppress(FileNotFoundError, NotADirectoryError), where._fd() as fd:
            st = where._lstat(fd, leaf)
            if st is not None and stat.S_ISDIR(st.st_mode):
                where.sub(leaf).check_tree()
                shutil.rmtree(leaf, dir_fd=fd)  # fd-relative: follows no link either
            elif st is not None:
                os.unlink(leaf, dir_fd=fd)

    def same_file(self, name: str, fd: int) -> bool:
        """Whether `name` is still the file open on `fd` (not released or replaced since)."""
        where, leaf = self._leaf(name)
        with contextlib.suppress(OSError), where._fd() as dfd:
            st = os.stat(leaf, dir_fd=dfd, follow_symlinks=False)
            return st.st_ino == os.fstat(fd).st_ino and st.st_dev == os.fstat(fd).st_dev
        return False

    def check_tree(self) -> None:
        """Refuse, before anything is removed, a folder holding a link anywhere below it."""
        with self._fd() as fd:
            for top, dirs, files, dfd in os.fwalk(dir_fd=fd, follow_symlinks=False):
                for name in dirs + files:
                    with contextlib.suppress(FileNotFoundError):  # gone since the listing
                        if stat.S_ISLNK(os.stat(name, dir_fd=dfd, follow_symlinks=False).st_mode):
                            raise _refuse_link(self.path / os.path.normpath(top) / name)

    def check_in_place(self, names: tuple[str, ...]) -> None:
        """Refuse, before anything is written, files among `names` that append() or open_lock()
        would refuse once the command has already written others."""
        with self._fd() as fd:
            for name in names:
                st = self._lstat(fd, name)
                if st is not None and (refusal := _not_in_place(self / name, st)):
                    raise refusal

    def empty(self, keep: tuple[str, ...] = ()) -> None:
        """Everything inside removed but `keep`, after check_tree: nothing goes when it refuses."""
        self.check_tree()
        with self._fd() as fd:
            names = [n for n in os.listdir(fd) if n not in keep]
        for name in names:
            self.remove(name)
