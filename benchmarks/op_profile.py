"""Where one update's time goes, operation by operation: XLA's own per-kernel trace.

JAX's profiler records every kernel ("thunk") that XLA:CPU runs, on whichever thread runs it.
This traces N loop updates (Agent.train_step: state donated, next behaviour included, the
paper's shapes: HalfCheetah's 17/6 dims, 2x256, batch 100), held to one core, and prints each
kernel's microseconds per update beside what it computes (the HLO op's name), then the totals
by kind: matrix products (YNNPACK fusions and Eigen dots), loops (Adam, activations, soft
updates), copies. Tracing slows a step by ~5%; read the shares, not the absolute times.

    python benchmarks/op_profile.py [--algos ddpg sac td3] [--updates 300] [--top 25]
"""

from __future__ import annotations

import argparse
import collections
import glob
import os
import re
import tempfile
import time

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false "
                                   "intra_op_parallelism_threads=1")


def kind(name: str) -> str:
    if name.startswith(("ynn_fusion", "dot")):
        return "matrix products"
    if name.startswith("copy"):
        return "copies"
    return "loops and the rest"


def profile(algo: str, updates: int, top: int) -> None:
    import jax
    from jax.profiler import ProfileData
    from throughput import paper_update

    agent, state, batch, obs = paper_update(algo)
    hlo = agent.train_step.lower(state, batch, obs).compile().as_text()
    what = {m.group(1): m.group(2) for m in re.finditer(
        r'^\s*%(\S+) = .*?op_name="([^"]*)"', hlo, re.M)}
    shape = {m.group(1): m.group(2) for m in re.finditer(r"^\s*%(\S+) = (\S+) ", hlo, re.M)}

    def run(n: int) -> float:
        nonlocal state
        t = time.perf_counter()
        for _ in range(n):
            state, _, _, behaviour = agent.train_step(state, batch, obs)
            jax.block_until_ready(behaviour)
        return (time.perf_counter() - t) / n * 1e3

    run(50)
    plain = run(updates)
    with tempfile.TemporaryDirectory() as tmp:
        with jax.profiler.trace(tmp):
            run(updates)
        data = ProfileData.from_file(glob.glob(f"{tmp}/**/*.xplane.pb", recursive=True)[0])
        us: collections.Counter[str] = collections.Counter()
        for plane in data.planes:
            for line in plane.lines:
                if not line.name.startswith("tf_XLA"):  # XLA's threads: one event per kernel
                    continue
                for ev in line.events:
                    if not ev.name.startswith(("ThunkExecutor", "end:")):
                        us[ev.name] += ev.duration_ns / 1e3 / updates
    print(f"\n{algo}: {plain:.2f} ms per update untraced; {sum(us.values()) / 1e3:.2f} ms in "
          f"{len(us)} kernels (the rest: dispatch, the executor, waiting)")
    for name, t in us.most_common(top):
        print(f"  {t:7.1f} us  {name:28s} {shape.get(name, ''):22s} {what.get(name, '')[-60:]}")
    by_kind: collections.Counter[str] = collections.Counter()
    for name, t in us.items():
        by_kind[kind(name)] += t
    print("  by kind: " + ", ".join(f"{k} {t / 1e3:.2f} ms" for k, t in by_kind.most_common()))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algos", nargs="+", default=["ddpg", "sac", "td3"])
    p.add_argument("--updates", type=int, default=300)
    p.add_argument("--top", type=int, default=25)
    p.add_argument("--core", type=int, default=None, help="hold the process to this core "
                   "(default: the last core it may use)")
    a = p.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {a.core if a.core is not None
                                 else max(os.sched_getaffinity(0))})
    for algo in a.algos:
        profile(algo, a.updates, a.top)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
