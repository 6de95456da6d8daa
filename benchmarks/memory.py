"""Replay memory per transition: ermrl's storage (each observation once) against storing obs and
next_obs both, for 1M HalfCheetah-shaped transitions (obs 17, action 6, 1000-step episodes).

Also ERM's split: a fraction of the transitions (in runs of a few steps, as AN2N's key states
come) goes to the key buffer, so both buffers see breaks in their episode streams.

    python benchmarks/memory.py [--transitions 1000000] [--key-fraction 0.1]
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from ermrl.replay import Storage, Transition

OBS, ACT, EPISODE = 17, 6, 1000


def pairs_bytes(n: int) -> int:
    """float32 obs, action, reward, next_obs, terminated: the layout before sharing."""
    return n * 4 * (2 * OBS + ACT + 2)


def fill(n: int, key_fraction: float, seed: int = 0) -> tuple[Storage, Storage]:
    rng = np.random.default_rng(seed)
    key, non = Storage(n, OBS, ACT), Storage(n, OBS, ACT)
    # float64 observations, as MuJoCo envs return them
    obs, action = rng.standard_normal(OBS), np.zeros(ACT, np.float32)
    in_key = False
    for t in range(n):
        nxt = rng.standard_normal(OBS)
        if key_fraction > 0 and rng.random() < 0.2:  # key runs of ~5 steps
            in_key = rng.random() < key_fraction
        (key if in_key else non).add(Transition(obs, action, 0.0, nxt, False))
        obs = nxt if (t + 1) % EPISODE else rng.standard_normal(OBS)
    return key, non


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--transitions", type=int, default=1_000_000)
    p.add_argument("--key-fraction", type=float, default=0.1)
    a = p.parse_args()
    n = a.transitions
    print(f"{'layout':>28} | {'MB':>7} | bytes/transition")
    print(f"{'obs + next_obs (float32)':>28} | {pairs_bytes(n) / 1e6:>7.1f} | {pairs_bytes(n) / n:.1f}")
    for name, frac in (("ermrl, one buffer", 0.0), (f"ermrl, ERM ({a.key_fraction:.0%} key)",
                                                    a.key_fraction)):
        key, non = fill(n, frac)
        stores = [s for s in (key, non) if len(s)]
        # Rows are allocated for the capacity (np.zeros: pages the OS maps only once written);
        # count the rows that hold transitions, and the side ring of end rows in full.
        used = sum((s.nbytes - s.ends.nbytes) / s.capacity * len(s) + s.ends.nbytes
                   for s in stores)
        ends = sum(s.ends_hi - s.ends_lo for s in stores)
        print(f"{name:>28} | {used / 1e6:>7.1f} | {used / n:.1f}  ({ends} end rows)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
