"""Where a sweep's runs execute: a local pool of worker processes (default) or Ray tasks
(ray_backend.py, which starts the same worker).

Either way each run is one `python -m ermrl.studies.worker` process held to one core of its own (the pool
places worker k on the k-th core that no other ermrl process holds; a Ray task claims a free
core of its node), writing the usual run folder. A run that fails is reported with the last line
it printed and the others go on. No JAX here.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ermrl.core import results
from ermrl.core.config import RunConfig, to_dict
from ermrl.core.folder import Folder
from ermrl.core.jitcache import compile_cache_defaults
from ermrl.core.threads import BLAS_ONE_THREAD, XLA_ONE_THREAD, announced_cores, core_is_free

WORK = "_sweep"  # <out>/_sweep/<run>.json (its config) and <run>.log (its output)


@dataclass
class Outcome:
    name: str
    ok: bool
    seconds: float
    error: str = ""
    log: str = ""
    attempts: int = 1
    code: int = 0


def retryable(code: int) -> bool:
    """A process that died or crashed is worth another attempt (it resumes from its checkpoint);
    bad input (2), non-finite training (3) and a failed write (4: a full disk) would only fail
    again."""
    return code not in (0, 2, 3, 4)


def child_env() -> dict[str, str]:
    """A worker's BLAS and Eigen on one thread (XLA's own pool follows the core it is held to).
    The user's own XLA_FLAGS are kept and the single-thread flags appended, as XLA reads the
    last. JAX's compilation cache on, in this machine's folder (ermrl.core.jitcache): a Ray task
    computes its own node's."""
    env = {**os.environ, **BLAS_ONE_THREAD, "PYTHONUNBUFFERED": "1"}
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {XLA_ONE_THREAD}".strip()
    compile_cache_defaults(env)
    return env


def _last_line(log: Path) -> str:
    try:
        lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1] if lines else ""


def slot_cores(workers: int) -> list[set[int]] | None:
    """The cores of each pool slot: slot k gets core k mod n of the n cores this process may use,
    so that runs side by side never share one (benchmarks/sweep_scaling.py measures the gain),
    the cores that another ermrl process holds (a second sweep, a `--cpu` run) counted last.
    None where affinity is not supported."""
    if not hasattr(os, "sched_setaffinity"):
        return None
    cores = sorted(os.sched_getaffinity(0), key=lambda c: (not core_is_free(c), c))
    return [{cores[k % len(cores)]} for k in range(workers)]


def start_worker(config: dict[str, Any], name: str, work: Folder,
                 cores: set[int] | None = None) -> tuple[subprocess.Popen, Path]:
    spec, log = work / f"{name}.json", work / f"{name}.log"
    work.write_json(spec.name, config)
    pin = None if cores is None else (lambda: os.sched_setaffinity(0, cores))
    with work.append(log.name, truncate_to=0) as f:
        proc = subprocess.Popen([sys.executable, "-m", "ermrl.studies.worker", str(spec)], stdout=f,
                                stderr=subprocess.STDOUT, env=child_env(), preexec_fn=pin)
    return proc, log


def outcome(name: str, rc: int, t0: float, log: Path, run_dir: Path) -> Outcome:
    error = "" if rc == 0 else (_last_line(log) or f"exit code {rc}")
    if rc < 0:
        error = f"killed by signal {-rc}"
    elif rc == 0 and not results.is_done(run_dir):  # a success is judged by the folder
        rc, error = 1, f"the worker exited 0 but '{run_dir}' holds no finished run"
    return Outcome(name, rc == 0, time.perf_counter() - t0, error, str(log), code=rc)


Tick = Callable[[list[RunConfig]], None]
Done = Callable[[Outcome], None]
Retry = Callable[[Outcome], None]


def execute_local(cfgs: list[RunConfig], out: Path, workers: int, retries: int, done: Done,
                  retry: Retry, tick: Tick, pin: bool = True) -> list[Outcome]:
    queue, outcomes = list(cfgs), list[Outcome]()
    running: dict[str, Any] = {}
    attempts = dict.fromkeys((c.name for c in cfgs), 0)
    cores, free = slot_cores(workers) if pin else None, list(range(workers))
    # The pool's cores are announced (their lock files held) for `--cpu auto` runs and Ray tasks.
    with announced_cores(set().union(*cores) if cores else ()):
        try:
            while queue or running:
                while queue and len(running) < workers:
                    cfg, slot = queue.pop(0), free.pop(0)
                    attempts[cfg.name] += 1
                    proc, log = start_worker(to_dict(cfg), cfg.name, Folder(out).sub(WORK),
                                             None if cores is None else cores[slot])
                    running[cfg.name] = (proc, log, time.perf_counter(), cfg, slot)
                time.sleep(0.25)
                for name, (proc, log, t0, cfg, slot) in list(running.items()):
                    if (rc := proc.poll()) is not None:
                        del running[name]
                        free.insert(0, slot)
                        o = outcome(name, rc, t0, log, cfg.run_dir())
                        o.attempts = attempts[name]
                        if not o.ok and retryable(o.code) and attempts[name] <= retries:
                            retry(o)
                            queue.insert(0, cfg)
                            continue
                        outcomes.append(o)
                        done(o)
                tick([job[3] for job in running.values()])
        finally:  # interrupted: stop the children rather than orphan them
            for proc, *_ in running.values():
                proc.terminate()
            for proc, *_ in running.values():
                proc.wait()
    return outcomes
