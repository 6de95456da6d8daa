"""SB3's TD3 with its own buffer against ermrl.sb3's ERMTD3 (AN2N + ERM) on Hopper-v5.

Both get SB3's TD3 defaults (400x300, lr 1e-3, batch 256) with the paper's 10,000 random
warm-up steps; TD3 explores with N(0, 0.1) action noise (RL Zoo's setting), ERMTD3 with AN2N's
defaults (0.05 everywhere, + 0.4 in key states). Every 5,000 steps both are evaluated on 10
deterministic episodes by SB3's EvalCallback (ERMTD3's own evaluation rounds, which feed its
dilemma memory, come on top). One process at a time, one torch thread: pin it with taskset.

    taskset -c 0 python benchmarks/sb3_hopper.py --steps 30000 --seeds 0 1 2 \\
        --out benchmarks/results/sb3-hopper

Writes OUT/<algo>-s<seed>.csv (step, mean_return, std_return) and prints the final table.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import TD3
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import NormalActionNoise

from ermrl.sb3 import ERMTD3

ENV = "Hopper-v5"


def run(algo: str, seed: int, steps: int, out: Path) -> list[tuple[int, float, float]]:
    kw = dict(learning_starts=10_000, seed=seed, verbose=0)
    if algo == "td3":
        model = TD3("MlpPolicy", ENV, action_noise=NormalActionNoise(np.zeros(3), 0.1 * np.ones(3)),
                    **kw)
    else:
        model = ERMTD3("MlpPolicy", ENV, **kw)
    model.set_logger(Logger(None, []))  # no SB3-<date> folder in /tmp
    # EvalCallback keeps its results only when given a log_path (evaluations.npz there)
    cb = EvalCallback(make_vec_env(ENV, seed=seed + 1000), eval_freq=5000, n_eval_episodes=10,
                      deterministic=True, verbose=0, log_path=str(out / f"{algo}-s{seed}"))
    t = time.time()
    model.learn(steps, callback=cb)
    rows = [(int(s), float(np.mean(r)), float(np.std(r)))
            for s, r in zip(cb.evaluations_timesteps, cb.evaluations_results)]
    with open(out / f"{algo}-s{seed}.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "mean_return", "std_return"])
        w.writerows((s, f"{m:.2f}", f"{d:.2f}") for s, m, d in rows)
    print(f"{algo} seed {seed}: final {rows[-1][1]:.1f} ({time.time() - t:.0f} s)", flush=True)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=30_000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--algos", nargs="+", default=["td3", "ermtd3"], choices=["td3", "ermtd3"])
    p.add_argument("--out", type=Path, default=Path("runs/sb3-hopper"))
    p.add_argument("--table", action="store_true", help="only print the table of OUT's files")
    a = p.parse_args()
    torch.set_num_threads(1)
    a.out.mkdir(parents=True, exist_ok=True)
    if not a.table:
        for seed in a.seeds:
            for algo in a.algos:
                run(algo, seed, a.steps, a.out)
    print(f"\n{ENV}: final evaluation (10 episodes) and mean over all evaluations, per seed")
    for algo in ("td3", "ermtd3"):
        files = sorted(a.out.glob(f"{algo}-s*.csv"))
        if not files:
            continue
        curves = [np.loadtxt(f, delimiter=",", skiprows=1, ndmin=2) for f in files]
        final = [c[-1, 1] for c in curves]
        print(f"{algo:7s} final " + " ".join(f"{x:7.1f}" for x in final)
              + f"  mean {np.mean(final):7.1f}   all-evaluations mean "
              + f"{np.mean([c[:, 1].mean() for c in curves]):7.1f}  ({len(files)} seeds, "
              + f"{int(curves[0][-1, 0])} steps)")


if __name__ == "__main__":
    main()
