"""Cost of each replay scheme: training steps/s against uniform replay, side by side.

For each algorithm, one run of the training loop per replay on HalfCheetah-v5 with the paper's
hyperparameters and a 1M-transition buffer (so PER's 32-ary trees have their full 4 levels), one
thread, in one process: after a warm-up that fills the buffers (ERM: its dilemma memory filled to
25,000 rows from its own buffer), blocks of env steps with their updates alternate between the
runs so that machine noise hits all alike. `erm` is the paper's method (AN2N + key/non-key
replay); the others use gaussian exploration, as their variants do.

    python benchmarks/replay_overhead.py [--algos sac] [--replays uniform per lap pal ere cer erm]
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


def make_run(algo: str, replay: str, out: Path, warmup: int):  # type: ignore[no-untyped-def]
    from ermrl.core.config import RunConfig
    from ermrl.training.loop import Run

    explore = "an2n" if replay == "erm" else "gaussian"
    cfg = RunConfig(algo=algo, env="HalfCheetah-v5", total_steps=1_000_000, warmup_steps=warmup,
                    replay=replay, explore=explore, out=out, progress=False)  # type: ignore[arg-type]
    return Run(cfg)


def fill_memory(run, rows: int) -> None:  # type: ignore[no-untyped-def]
    """run: a loop.Run; its step engine's dilemma memory gets `rows` stored states."""
    import numpy as np

    run = run.engine
    store = run.replay.non
    idx = np.random.default_rng(0).integers(0, len(store), rows)
    run.explorer.memory.add(store.obs[store.slots(idx)])


def steps(run, t0: int, n: int) -> float:  # type: ignore[no-untyped-def]
    from ermrl.training.logwindow import LogWindow

    run = run.engine
    start = time.perf_counter()
    for t in range(t0, t0 + n):
        run.step(t)
    # keep the windows small (no train.csv row is written here): a fresh one, and the
    # components' drained
    run.window = LogWindow(t_start=t0 + n)
    run.explorer.train_row(n)
    run.replay.train_row()
    return time.perf_counter() - start


def measure(algo: str, replays: list[str], blocks: int, block_steps: int,
            memory_rows: int = 25_000) -> dict[str, float]:
    """Steps/s of each replay (same algorithm, interleaved blocks)."""
    warmup = 2000
    with tempfile.TemporaryDirectory() as tmp:
        runs = {k: make_run(algo, k, Path(tmp) / k, warmup) for k in replays}
        for r in runs.values():
            for t in range(warmup):
                r.engine.env_step(t)
        if "erm" in runs:
            fill_memory(runs["erm"], memory_rows)
        for r in runs.values():
            steps(r, warmup, 1000)  # compile, and one ERE phase; not timed
        t, secs = warmup + 1000, dict.fromkeys(runs, 0.0)
        for _ in range(blocks):
            for k, r in runs.items():
                secs[k] += steps(r, t, block_steps)
            t += block_steps
        for r in runs.values():
            r.close()
    return {k: blocks * block_steps / s for k, s in secs.items()}


def main() -> int:
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")  # as loop.run does
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algos", nargs="+", default=["sac"])
    p.add_argument("--replays", nargs="+",
                   default=["uniform", "per", "lap", "pal", "ere", "cer", "erm"])
    p.add_argument("--blocks", type=int, default=5)
    p.add_argument("--block-steps", type=int, default=1000,
                   help="a multiple of 1000 gives ERE whole HalfCheetah episodes")
    a = p.parse_args()
    replays = ["uniform", *[r for r in a.replays if r != "uniform"]]
    print(f"{'algo':>5} | {'replay':>8} | {'steps/s':>8} | vs uniform")
    result = []
    for algo in a.algos:
        sps = measure(algo, replays, a.blocks, a.block_steps)
        for k, v in sps.items():
            over = sps["uniform"] / v - 1.0
            print(f"{algo:>5} | {k:>8} | {v:>8.1f} | {100 * over:+.1f}%")
            if k != "uniform":
                result.append(f"{algo}_{k}={over:.3f}")
    print("RESULT " + " ".join(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
