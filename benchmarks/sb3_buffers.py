"""ermrl.sb3's buffers against SB3's own ReplayBuffer, side by side: time to add a transition,
time to sample a batch (torch tensors out), and bytes held, at HalfCheetah's sizes (17-dim
observations, 6-dim actions) with `--fill` transitions stored (episodes of 1000 steps).

    taskset -c 0 python benchmarks/sb3_buffers.py            # ~1 minute
    taskset -c 0 python benchmarks/sb3_buffers.py --fill 1000000

Last line: RESULT <name>_sample_vs_sb3=.. (time ratio, < 1 is faster) ... for each buffer.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer

from ermrl.sb3 import (
    CERReplayBuffer,
    EREReplayBuffer,
    ERMReplayBuffer,
    LinearReplayBuffer,
    PrioritizedReplayBuffer,
)

OBS, ACT = spaces.Box(-np.inf, np.inf, (17,), np.float32), spaces.Box(-1, 1, (6,), np.float32)


def nbytes(buf) -> int:
    if isinstance(buf, ReplayBuffer) and not hasattr(buf, "replay"):
        return sum(getattr(buf, k).nbytes for k in ("observations", "next_observations",
                                                  "actions", "rewards", "dones", "timeouts"))
    r = buf.replay
    stores = [getattr(r, k) for k in ("storage", "key", "non") if hasattr(r, k)] or \
        [r.base.storage]
    sampler = getattr(r, "sampler", None)
    trees = sum(level.nbytes for t in (getattr(sampler, "sum", None), getattr(sampler, "min", None))
                if t is not None for level in t.levels)
    return sum(s.nbytes for s in stores) + trees


def fill(buf, n: int, rng: np.random.Generator) -> float:
    obs = rng.normal(size=(1, 17)).astype(np.float32)
    t = time.perf_counter()
    for i in range(n):
        nxt = rng.normal(size=(1, 17)).astype(np.float32)
        end = (i + 1) % 1000 == 0
        if hasattr(buf, "next_keys"):
            buf.next_keys = np.array([i % 10 == 0])
        buf.add(obs, nxt, np.zeros((1, 6), np.float32), np.ones(1), np.array([end]),
                [{"TimeLimit.truncated": end}])
        obs = nxt
    return (time.perf_counter() - t) / n


def sample_time(buf, batch: int, reps: int) -> float:
    if hasattr(buf, "progress"):
        buf.progress = 0.5
    for _ in range(20):
        buf.sample(batch)
    t = time.perf_counter()
    for _ in range(reps):
        buf.sample(batch)
        if hasattr(buf, "priorities") and buf.priorities:
            buf.update_priorities(np.abs(np.random.default_rng(0).normal(size=batch)))
    return (time.perf_counter() - t) / reps


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fill", type=int, default=100_000)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--reps", type=int, default=2000)
    a = p.parse_args()
    torch.set_num_threads(1)
    np.random.seed(0)
    cap = max(a.fill, 1000)
    kw = dict(device="cpu", total_timesteps=a.fill)
    contenders = {
        "sb3": ReplayBuffer(cap, OBS, ACT, device="cpu"),
        "linear": LinearReplayBuffer(cap, OBS, ACT, **kw),
        "erm": ERMReplayBuffer(cap, OBS, ACT, **kw),
        "per": PrioritizedReplayBuffer(cap, OBS, ACT, priorities=True, **kw),
        "ere": EREReplayBuffer(cap, OBS, ACT, **kw),
        "cer": CERReplayBuffer(cap, OBS, ACT, **kw),
    }
    rows = {}
    for name, buf in contenders.items():
        add = fill(buf, a.fill, np.random.default_rng(0))
        rows[name] = (add, sample_time(buf, a.batch, a.reps), nbytes(buf))
    print(f"{a.fill} transitions stored, batch {a.batch}, one thread")
    print(f"{'buffer':8s} {'add us':>8s} {'sample us':>10s} {'MB':>8s}")
    for name, (add, smp, mem) in rows.items():
        print(f"{name:8s} {add * 1e6:8.1f} {smp * 1e6:10.1f} {mem / 2**20:8.1f}")
    base = rows["sb3"]
    print("RESULT " + " ".join(f"{n}_sample_vs_sb3={r[1] / base[1]:.2f} {n}_add_vs_sb3="
                               f"{r[0] / base[0]:.2f} {n}_bytes_vs_sb3={r[2] / base[2]:.2f}"
                               for n, r in rows.items() if n != "sb3"))


if __name__ == "__main__":
    main()
