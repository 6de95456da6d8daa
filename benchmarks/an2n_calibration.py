"""Calibrate AN2N's key-state gate: the realised key-generation fraction over training.

For each task and gate setting, one TD3 + ERM run (the paper's protocol otherwise); the table
shows `key_fraction_generated` (share of env steps whose state was flagged key) averaged over
windows of training. Results feed docs/an2n-calibration.md.

    python benchmarks/an2n_calibration.py --steps 50000 --out runs/calibration

Each run is one process with one thread; --workers run side by side. Finished runs are reused.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ENVS = ["HalfCheetah-v5", "Hopper-v5", "Walker2d-v5", "Swimmer-v5"]
GATES = ["0.9", "0.95", "0.98", "0.99", "quantile"]
ONE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def run_one(args: tuple[str, str, int, int, str]) -> Path:
    env, gate, steps, seed, out = args
    from ermrl import train
    from ermrl.core.config import AN2NConfig, RunConfig
    from ermrl.core.results import is_done

    if gate.startswith("quantile"):  # "quantile" follows Prt_t; "quantile:0.1" a fixed fraction
        frac = float(gate.split(":")[1]) if ":" in gate else None
        an2n = AN2NConfig(gate="quantile", target_fraction=frac)
    else:
        an2n = AN2NConfig(tau_sim=float(gate))
    run_dir = Path(out) / f"{env}-{gate.replace(':', '_')}-s{seed}"
    if is_done(run_dir):
        return run_dir
    cfg = RunConfig(algo="td3", env=env, replay="erm", explore="an2n", an2n=an2n,
                    total_steps=steps, seed=seed, out=run_dir, overwrite=True, progress=False)
    return train(cfg)


def windows(run_dir: Path, edges: list[int]) -> list[float]:
    rows = list(csv.DictReader((run_dir / "train.csv").open()))
    out = []
    for lo, hi in itertools.pairwise(edges):
        vals = [float(r["key_fraction_generated"]) for r in rows if lo < int(r["step"]) <= hi]
        out.append(sum(vals) / max(len(vals), 1))
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=50_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--envs", nargs="+", default=ENVS)
    p.add_argument("--gates", nargs="+", default=GATES)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--out", default="runs/calibration")
    a = p.parse_args()
    os.environ["XLA_FLAGS"] = ONE_THREAD
    jobs = [(e, g, a.steps, a.seed, a.out) for e in a.envs for g in a.gates]
    with ProcessPoolExecutor(a.workers) as pool:
        dirs = list(pool.map(run_one, jobs))
    warm = 10_000
    edges = [warm] + [warm + (a.steps - warm) * i // 4 for i in range(1, 5)]
    head = " | ".join(f"{lo // 1000}k-{hi // 1000}k" for lo, hi in itertools.pairwise(edges))
    print(f"| env | gate | {head} | final eval return |")
    print("|---|---|" + "---|" * (len(edges) - 1) + "---|")
    for (env, gate, *_), d in zip(jobs, dirs):
        fr = " | ".join(f"{100 * x:.1f}%" for x in windows(d, edges))
        final = list(csv.DictReader((d / "eval.csv").open()))[-1]["mean_return"]
        print(f"| {env} | {gate} | {fr} | {float(final):.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
