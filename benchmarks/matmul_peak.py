"""One matrix product alone against the core's FLOP peak (issue 46, item 3).

Times the update's largest products, jitted, on one core with XLA's CPU threading off (as
op_profile.py runs the update): x W for x 100x256 and W 256x256 (a hidden layer), the twin
critics' batched f32[2,100,256] x f32[2,256,256], and the weight gradient x^T dy (256x100 by
100x256). Prints GFLOP/s beside the core's peak:

    peak = FMA pipes x float32 lanes per pipe x 2 flops per FMA x clock

lanes are 16 with avx512f in /proc/cpuinfo's flags, else 8 with avx2 (else 4); the pipes are 2
(AMD Zen 3/4 and the Xeon Scalable parts these machines come as; `--pipes` says otherwise);
the clock is /proc/cpuinfo's "cpu MHz" of the core (a VM's figure, not a boost clock, so the
peak may be low). Compare the products' rates here with the update's from op_profile.py's
kernel times.

    python benchmarks/matmul_peak.py [--repeat 2000] [--core 1] [--pipes 2]
"""

from __future__ import annotations

import argparse
import os
import re
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false "
                                   "intra_op_parallelism_threads=1")


def cpu() -> tuple[str, int, float]:
    """(name, float32 lanes per vector, MHz) from /proc/cpuinfo."""
    text = Path("/proc/cpuinfo").read_text()
    flags = set(re.search(r"^flags\s*:\s*(.*)$", text, re.M).group(1).split())
    name = re.search(r"^model name\s*:\s*(.*)$", text, re.M).group(1).strip()
    family = re.search(r"^cpu family\s*:\s*(\d+)", text, re.M).group(1)
    model = re.search(r"^model\s*:\s*(\d+)", text, re.M).group(1)
    mhz = float(re.search(r"^cpu MHz\s*:\s*([\d.]+)", text, re.M).group(1))
    lanes = 16 if "avx512f" in flags else 8 if "avx2" in flags else 4
    return f"{name} (family {family} model {model})", lanes, mhz


def time_it(f: Any, args: tuple[Any, ...], repeat: int) -> float:
    import jax

    for _ in range(50):
        jax.block_until_ready(f(*args))
    best = []
    for _ in range(5):  # the best of five batches of `repeat`: the machine's speed moves
        t = time.perf_counter()
        for _ in range(repeat):
            out = f(*args)
        jax.block_until_ready(out)
        best.append((time.perf_counter() - t) / repeat)
    return min(best)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--repeat", type=int, default=2000)
    p.add_argument("--core", type=int, default=None)
    p.add_argument("--pipes", type=int, default=2)
    a = p.parse_args()
    if a.core is not None:
        os.sched_setaffinity(0, {a.core})
    import jax
    import jax.numpy as jnp

    name, lanes, mhz = cpu()
    peak = a.pipes * lanes * 2 * mhz / 1e3
    print(f"{name}: {lanes} float32 lanes, {a.pipes} FMA pipes, {mhz:.0f} MHz -> peak "
          f"{peak:.1f} GFLOP/s per core (pinned to core {a.core})")
    key = jax.random.split(jax.random.PRNGKey(0), 3)
    x = jax.random.normal(key[0], (100, 256))
    w = jax.random.normal(key[1], (256, 256))
    x2, w2 = jnp.stack([x, x]), jnp.stack([w, w])
    dy = jax.random.normal(key[2], (100, 256))
    cases = {
        "x W            f32[100,256] x f32[256,256]": (jax.jit(lambda a, b: a @ b), (x, w), 1),
        "twins x W      f32[2,100,256] x f32[2,256,256]":
            (jax.jit(lambda a, b: jnp.einsum("nbi,nio->nbo", a, b)), (x2, w2), 2),
        "x^T dy         f32[256,100] x f32[100,256]": (jax.jit(lambda a, b: a.T @ b), (x, dy), 1),
    }
    for label, (f, args, n) in cases.items():
        s = time_it(f, args, a.repeat)
        gflops = n * 2 * 100 * 256 * 256 / s / 1e9
        print(f"  {label}: {s * 1e6:7.1f} us  {gflops:6.1f} GFLOP/s  {gflops / peak:5.1%} of peak")


if __name__ == "__main__":
    main()
