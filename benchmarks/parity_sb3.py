"""Parity with the anchor: ermrl against Stable-Baselines3 with identical hyperparameters.

Both libraries train the same algorithm with the paper's settings (2x256 ReLU, Adam lr 1e-3,
gamma 0.99, tau 0.005, batch 100, 1e4 random warm-up steps, buffer 1e6, one update per step; TD3
target noise 0.2, clip 0.5, delay 2, exploration std 0.1; SAC auto alpha, target entropy -dim(A)),
one thread each, and are evaluated by the same code: every --eval-every steps, 10 deterministic
episodes on a separate env seeded seed + 100.

    python benchmarks/parity_sb3.py --algo td3 --env Hopper-v5 --steps 50000 --seeds 0 1 2

Needs the bench extra (pip install -c constraints.txt -e '.[bench]': constraints.txt pins torch's
CPU build). Prints both curves side by side and a sanity check, not a statistical test: PASS when
ermrl's mean final return is not lower than SB3's by more than the seed-to-seed spread (the larger
of the two standard deviations).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ONE_THREAD = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"


def eval_policy(env_id: str, seed: int, act, episodes: int, env_state: dict) -> float:
    """Mean return of `episodes` deterministic episodes; the eval env persists across calls."""
    import gymnasium as gym

    from ermrl.training.envs import make_env

    if "env" not in env_state:
        env_state["env"] = make_env(env_id, rescale=False)
        env_state["env"].reset(seed=seed + 100)
    env: gym.Env = env_state["env"]
    rets = []
    for _ in range(episodes):
        obs, _ = env.reset()
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(act(obs))
            total += float(r)
            done = term or trunc
        rets.append(total)
    return float(np.mean(rets))


def run_sb3(algo: str, env_id: str, steps: int, seed: int, eval_every: int) -> dict:
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.noise import NormalActionNoise

    from ermrl.training.envs import make_env

    torch.set_num_threads(1)
    env = make_env(env_id, rescale=False)
    n_act = env.action_space.shape[0]
    common = dict(learning_rate=1e-3, buffer_size=1_000_000, learning_starts=10_000,
                  batch_size=100, tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1,
                  policy_kwargs=dict(net_arch=[256, 256]), seed=seed, device="cpu", verbose=0)
    if algo == "td3":
        noise = NormalActionNoise(np.zeros(n_act), 0.1 * np.ones(n_act))
        model = TD3("MlpPolicy", env, action_noise=noise, policy_delay=2,
                    target_policy_noise=0.2, target_noise_clip=0.5, **common)
    else:
        model = SAC("MlpPolicy", env, ent_coef="auto", target_entropy="auto", **common)
    model.set_logger(Logger(None, []))  # no SB3-<date> folder in /tmp for each learn()
    curve, state, t0 = [], {}, time.perf_counter()

    def act(o):  # type: ignore[no-untyped-def]
        return model.predict(o, deterministic=True)[0]

    curve.append((0, eval_policy(env_id, seed, act, 10, state)))
    done = 0
    while done < steps:
        chunk = min(eval_every, steps - done)
        model.learn(chunk, reset_num_timesteps=False)
        done += chunk
        curve.append((done, eval_policy(env_id, seed, act, 10, state)))
    return {"lib": "sb3", "seed": seed, "curve": curve, "seconds": time.perf_counter() - t0}


def run_ermrl(algo: str, env_id: str, steps: int, seed: int, eval_every: int, out: str) -> dict:
    import csv

    from ermrl import train
    from ermrl.core.config import RunConfig

    t0 = time.perf_counter()
    cfg = RunConfig(algo=algo, env=env_id, total_steps=steps, seed=seed, eval_every=eval_every,
                    out=Path(out) / f"ermrl-{algo}-s{seed}", overwrite=True, progress=False)
    run_dir = train(cfg)
    rows = list(csv.DictReader((run_dir / "eval.csv").open()))
    curve = [(int(r["step"]), float(r["mean_return"])) for r in rows]
    return {"lib": "ermrl", "seed": seed, "curve": curve, "seconds": time.perf_counter() - t0}


def job(args: tuple) -> dict:
    lib, *rest = args
    return run_sb3(*rest[:5]) if lib == "sb3" else run_ermrl(*rest)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algo", choices=["td3", "sac"], default="td3")
    p.add_argument("--env", default="Hopper-v5")
    p.add_argument("--steps", type=int, default=50_000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--eval-every", type=int, default=4000)
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--out", default="runs/parity")
    a = p.parse_args()
    os.environ["XLA_FLAGS"] = ONE_THREAD
    Path(a.out).mkdir(parents=True, exist_ok=True)
    jobs = [(lib, a.algo, a.env, a.steps, s, a.eval_every, a.out) for s in a.seeds
            for lib in ("sb3", "ermrl")]
    with ProcessPoolExecutor(a.workers) as pool:
        res = list(pool.map(job, jobs))
    (Path(a.out) / f"parity-{a.algo}-{a.env}.json").write_text(json.dumps(res, indent=1))
    curves = {lib: np.array([[r for _, r in x["curve"]] for x in res if x["lib"] == lib])
              for lib in ("sb3", "ermrl")}
    steps = [s for s, _ in res[0]["curve"]]
    print(f"{a.algo} on {a.env}, seeds {a.seeds}: mean eval return ± std over seeds")
    print(f"{'step':>8} | {'SB3':>18} | {'ermrl':>18}")
    for i, s in enumerate(steps):
        cells = [f"{c[:, i].mean():8.1f} ± {c[:, i].std():7.1f}" for c in curves.values()]
        print(f"{s:>8} | {cells[0]:>18} | {cells[1]:>18}")
    secs = {lib: np.mean([x["seconds"] for x in res if x["lib"] == lib]) for lib in curves}
    print(f"wall seconds per run: SB3 {secs['sb3']:.0f}, ermrl {secs['ermrl']:.0f} "
          f"(ratio {secs['sb3'] / secs['ermrl']:.2f}x)")
    fs, fe = curves["sb3"][:, -1], curves["ermrl"][:, -1]
    spread = max(fs.std(), fe.std())
    ok = fe.mean() >= fs.mean() - spread
    print(f"final: SB3 {fs.mean():.1f} ± {fs.std():.1f}, ermrl {fe.mean():.1f} ± {fe.std():.1f}; "
          f"gap {fe.mean() - fs.mean():+.1f}, spread {spread:.1f} -> {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
