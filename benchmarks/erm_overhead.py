"""Cost of the paper's method: steps/s with --erm against uniform replay + gaussian noise.

For each algorithm, two runs of the training loop on HalfCheetah-v5 with the paper's
hyperparameters, one thread, side by side in one process: after a warm-up that fills the buffers,
the ERM run's dilemma memory is filled to 25,000 rows (states from its own buffer), and blocks of
env step + update alternate between the two runs so that machine noise hits both alike.

    python benchmarks/erm_overhead.py [--blocks 10] [--block-steps 300]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false "
                                   "intra_op_parallelism_threads=1")


def make_run(algo: str, erm: bool, out: Path, warmup: int):  # type: ignore[no-untyped-def]
    from ermrl.config import RunConfig
    from ermrl.loop import Run

    kw = dict(replay="erm", explore="an2n") if erm else {}
    cfg = RunConfig(algo=algo, env="HalfCheetah-v5", total_steps=1_000_000, warmup_steps=warmup,
                    out=out, progress=False, **kw)
    return Run(cfg)


def fill_memory(run, rows: int) -> None:  # type: ignore[no-untyped-def]
    import numpy as np

    store = run.replay.non
    idx = np.random.default_rng(0).integers(0, len(store), rows)
    run.explorer.memory.add(store.obs[store.slots(idx)])


def steps(run, t0: int, n: int) -> float:  # type: ignore[no-untyped-def]
    start = time.perf_counter()
    for t in range(t0, t0 + n):
        run.env_step(t)
        run.update(t)
    run.window.update(metrics=[], key_batch=[], sims=[])  # keep the log window small
    return time.perf_counter() - start


def main() -> int:
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")  # as loop.run does
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algos", nargs="+", default=["sac", "td3", "ddpg"])
    p.add_argument("--blocks", type=int, default=10)
    p.add_argument("--block-steps", type=int, default=300)
    p.add_argument("--memory-rows", type=int, default=25_000)
    a = p.parse_args()
    warmup = 2000
    print(f"{'algo':>5} | {'uniform+gaussian':>17} | {'erm (an2n)':>11} | overhead")
    for algo in a.algos:
        with tempfile.TemporaryDirectory() as tmp:
            runs = {k: make_run(algo, k == "erm", Path(tmp) / k, warmup) for k in ("base", "erm")}
            for r in runs.values():
                for t in range(warmup):
                    r.env_step(t)
            fill_memory(runs["erm"], a.memory_rows)
            for r in runs.values():
                steps(r, warmup, 50)  # compile, not timed
            t, secs = warmup + 50, dict.fromkeys(runs, 0.0)
            for _ in range(a.blocks):
                for k, r in runs.items():
                    secs[k] += steps(r, t, a.block_steps)
                t += a.block_steps
            n = a.blocks * a.block_steps
            sps = {k: n / s for k, s in secs.items()}
            over = sps["base"] / sps["erm"] - 1.0
            print(f"{algo:>5} | {sps['base']:>11.1f} st/s | {sps['erm']:>5.1f} st/s | "
                  f"{100 * over:+.1f}%  (memory {len(runs['erm'].explorer.memory)} rows)")
            for r in runs.values():
                r.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
