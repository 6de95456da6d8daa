"""Where a training step's time goes: each phase of the loop timed on its own.

HalfCheetah-v5, the paper's hyperparameters, uniform replay, one thread, after a warm-up. The
update (Agent.train_step, which also computes the next behaviour) is waited for so that its time
is not billed to the next phase. The phases are the step engine's own methods (Engine.behaviour, explore,
transition, store, advance, draw, learn), called in the loop's order, so nothing is copied.

    python benchmarks/step_profile.py [--algos td3 sac ddpg] [--steps 1500] [--replay erm]

`--replay erm` profiles the paper's method instead (AN2N with a dilemma memory of 25,000 rows,
key/non-key replay), to show where its cost over uniform replay lies.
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
sys.path.insert(0, str(Path(__file__).parent))

from replay_overhead import fill_memory, make_run

PHASES = ("behaviour", "explore", "env", "add", "sample", "update")


def profile(algo: str, steps: int, replay: str = "uniform") -> tuple[float, dict[str, float]]:
    import jax

    with tempfile.TemporaryDirectory() as tmp:
        session = make_run(algo, replay, Path(tmp) / algo, 1000)
        r = session.engine  # the phases are the step engine's (engine.Engine)
        for t in range(1000):
            r.env_step(t)
        if replay == "erm":
            fill_memory(r, 25_000)
        for t in range(1000, 1300):  # compile
            r.step(t)
        jax.block_until_ready(r.state)
        secs, clock = dict.fromkeys(PHASES, 0.0), time.perf_counter
        start = clock()
        for t in range(1300, 1300 + steps):  # Engine.env_step and Engine.update, phase by phase
            a = clock()
            loc, scale = r.behaviour()
            b = clock()
            action, key = r.explore(t, loc, scale)
            c = clock()
            nxt, reward, terminated, truncated = r.transition(action)
            d = clock()
            r.store(action, reward, nxt, terminated, key, truncated)
            e = clock()
            r.advance(reward, nxt, terminated or truncated)
            f = clock()
            sample = r.draw(t)
            g = clock()
            r.learn(t, sample)
            jax.block_until_ready(r.next_behaviour)
            h = clock()
            for k, dt in zip(PHASES, (b - a, c - b, d - c, e - d, g - f, h - g)):
                secs[k] += dt
        total = clock() - start
        session.close()
    return steps / total, {k: v / steps * 1e3 for k, v in secs.items()}


def main() -> int:
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algos", nargs="+", default=["td3", "sac", "ddpg"])
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--replay", choices=["uniform", "erm"], default="uniform")
    a = p.parse_args()
    print(f"{'algo':>5} | {'steps/s':>7} | " + " | ".join(f"{k:>9}" for k in PHASES) + "  (ms)")
    for algo in a.algos:
        sps, ms = profile(algo, a.steps, a.replay)
        print(f"{algo:>5} | {sps:>7.0f} | " + " | ".join(f"{ms[k]:>9.3f}" for k in PHASES))
    return 0


if __name__ == "__main__":
    sys.exit(main())
