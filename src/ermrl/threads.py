"""BLAS and Eigen on one thread unless the user says otherwise: set before JAX is imported.

These flags do not bound XLA's own intra-op pool (the `tf_XLAEigen` threads that run the
update's fused kernels): that pool has one thread per core the process may use when JAX starts.
A lone free run on 2 cores computes on two of them (measured 2026-12-17: two such threads at
72% each, and the run 55% faster than held to one core); a sweep worker is held to its own core
before JAX starts, which is what makes it one compute thread (docs/performance.md). Stdlib
only: imported before JAX.
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping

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
