"""BLAS and Eigen on one thread unless the user says otherwise: set before JAX is imported.

These flags do not bound XLA's own intra-op pool (the `tf_XLAEigen` threads that run the
update's fused kernels): that pool has one thread per core the process may use when JAX starts.
A lone free run on 2 cores computes on two of them (measured 2026-12-17: two such threads at
72% each, and the run 55% faster than held to one core); a sweep worker is held to its own core
before JAX starts, which is what makes it one compute thread (docs/performance.md). Stdlib
only: imported before JAX.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterable, Iterator, MutableMapping
from pathlib import Path
from typing import IO

XLA_ONE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
BLAS_ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def single_thread_defaults(environ: MutableMapping[str, str] | None = None) -> bool:
    """Set XLA_FLAGS and the BLAS thread counts to one thread where the user set none of their
    own. Returns False (and changes nothing) once JAX is imported in this process, where the
    flags could no longer take effect."""
    env = os.environ if environ is None else environ
    if environ is None and "jax" in sys.modules:
        return False
    env.setdefault("XLA_FLAGS", XLA_ONE_THREAD)
    for k, v in BLAS_ONE_THREAD.items():
        env.setdefault(k, v)
    return True


def try_lock_core(core: int, folder: Path | None = None) -> IO[str] | None:
    """The lock file of `core`, now held by this process (close it to let go), or None if another
    ermrl process holds it. One file per core, in $ERMRL_CORE_LOCKS or under TMPDIR; flock, so
    the kernel drops it when the holder dies."""
    import fcntl

    from ermrl.core.folder import Folder

    # Under a shared TMPDIR the folder is walked to without following a link: another user's
    # link there is refused, not written through.
    given = folder or os.environ.get("ERMRL_CORE_LOCKS")
    where = (Folder(Path(given)) if given else
             Folder(Path(tempfile.gettempdir())).sub(f"ermrl-cores-{os.getuid()}"))
    f = where.append(f"core-{core}.lock")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        return None
    return f


def core_is_free(core: int, folder: Path | None = None) -> bool:
    """Whether no other ermrl process holds `core`'s lock file now (a probe: it is let go)."""
    if (f := try_lock_core(core, folder)) is None:
        return False
    f.close()
    return True


@contextlib.contextmanager
def claimed_core(folder: Path | None = None) -> Iterator[set[int] | None]:
    """A core of this node that no other ermrl process holds, for as long as the block runs (Ray
    tasks and `--cpu auto`). Ray counts a task's CPUs but does not say which core is its own,
    and an unpinned run starts XLA threads for every core it may use: runs side by side would
    then share cores. None where affinity is not supported or every core is taken (the run
    then goes free rather than share a core)."""
    if not hasattr(os, "sched_setaffinity"):
        yield None
        return
    for core in sorted(os.sched_getaffinity(0)):
        if (f := try_lock_core(core, folder)) is not None:
            try:
                yield {core}
            finally:
                f.close()
            return
    yield None


@contextlib.contextmanager
def announced_cores(cores: Iterable[int], folder: Path | None = None) -> Iterator[None]:
    """Hold the lock files of the cores this process places runs on (a pool's slots, `--cpu N`)
    where no one else holds them, so that `--cpu auto` runs and Ray tasks look elsewhere."""
    with contextlib.ExitStack() as stack:
        if hasattr(os, "sched_setaffinity"):
            for core in sorted(set(cores)):
                if (f := try_lock_core(core, folder)) is not None:
                    stack.callback(f.close)
        yield


@contextlib.contextmanager
def held_core(cpu: int | str | None) -> Iterator[None]:
    """Hold this process to core `cpu`, to a claimed one ('auto'), or leave it free (None), for
    as long as the block runs. Call it before JAX's backend starts: its threads inherit it."""
    if cpu == "auto":
        with claimed_core() as core:
            if core is None:
                print("ermrl: --cpu auto: every core this process may use is held by another ermrl run; "
                      "leaving its affinity as it is", file=sys.stderr)
            else:
                os.sched_setaffinity(0, core)
            yield
        return
    if cpu is None:
        yield
        return
    with announced_cores({int(cpu)}):
        os.sched_setaffinity(0, {int(cpu)})
        yield
