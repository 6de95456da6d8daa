"""Does a sweep of two runs on two cores make twice one run's steps/s? One SAC run alone (pinned,
then free), then two side by side with the pool's pinning (worker k on core k) and without it.

    python benchmarks/sweep_scaling.py [--steps 6000] [--env HalfCheetah-v5]

Each run: the paper's SAC settings, 1000 warm-up steps, no evaluation until its end. steps/s is
the mean of the learning-phase train.csv rows (what a run reports). Last line:
RESULT one=... one_free=... pinned=... free=... pinned_scaling=... free_scaling=... pinning_gain=...
(scalings are against the lone pinned run; pinning_gain is two pinned over two free)
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from ermrl.core import results
from ermrl.studies.sweep import SweepArgs, run_sweep


def sweep(out: Path, seeds: list[int], steps: int, env: str, pin: bool) -> float:
    grid = out.with_suffix(".toml")
    grid.write_text(f'algos = ["sac"]\nenvs = ["{env}"]\nseeds = {seeds}\n[overrides]\n'
                    f"total_steps = {steps}\nwarmup_steps = 1000\neval_every = {steps}\n"
                    "eval_episodes = 1\nlog_every = 500\ncheckpoint_every = 0\n")
    run_sweep(SweepArgs(file=grid, out=out, workers=len(seeds), pin_cores=pin))
    total = 0.0
    for d in sorted(p for p in out.iterdir() if (p / results.TRAIN).is_file()):
        rows = [r for r in results.read_csv(d / results.TRAIN) if int(r["step"]) > 1500]
        total += sum(float(r["steps_per_sec"]) for r in rows) / len(rows)
    return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--env", default="HalfCheetah-v5")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        one = sweep(Path(tmp, "one"), [0], a.steps, a.env, True)
        one_free = sweep(Path(tmp, "one_free"), [0], a.steps, a.env, False)
        pinned = sweep(Path(tmp, "pinned"), [0, 1], a.steps, a.env, True)
        free = sweep(Path(tmp, "free"), [0, 1], a.steps, a.env, False)
    print(f"one run: {one:.0f} steps/s pinned, {one_free:.0f} free; two pinned: {pinned:.0f} "
          f"({pinned / one:.2f}x); two free: {free:.0f} ({free / one:.2f}x)")
    print(f"RESULT one={one:.0f} one_free={one_free:.0f} pinned={pinned:.0f} free={free:.0f} "
          f"pinned_scaling={pinned / one:.2f} free_scaling={free / one:.2f} "
          f"pinning_gain={pinned / free:.3f}")


if __name__ == "__main__":
    main()
