"""Training throughput: ermrl against Stable-Baselines3 and sbx (its JAX twin), side by side in
one run.

On HalfCheetah-v5 with the paper's hyperparameters (2x256, batch 100, lr 1e-3, one update per env
step), one compute thread each, after a warm-up: env steps per second (env step + action + update)
of SB3, sbx and ermrl for SAC, TD3 and DDPG; of ermrl with --erm against ermrl uniform (dilemma
memory of 25,000 rows); the time of one SAC (and DDPG) update against its matrix products alone
(the floor);
and ermrl SAC with every thread of the process held to one core against free (pinning_gain > 1:
pinned is faster). Blocks of steps alternate between the contenders so machine noise hits all
alike. By default the whole process is held to one core (as a sweep worker is); --unpinned leaves
it free.

    python benchmarks/throughput.py            # 6-15 minutes, by machine
    python benchmarks/throughput.py --quick    # 3-5 minutes
    python benchmarks/throughput.py --quick --repeat 5   # five fresh processes: medians, ranges

Needs the bench extra (Stable-Baselines3, sbx-rl, torch==2.13.0 CPU). Last line:
RESULT sac_vs_sb3=.. sac_vs_sbx=.. td3_vs_sb3=.. td3_vs_sbx=.. ddpg_vs_sb3=.. ddpg_vs_sbx=..
       erm_overhead=.. floor_sac=.. floor_ddpg=.. pinning_gain=.. pinned=0|1
(with --repeat N: the medians over the N processes, after a line with the ratios' ranges)
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ["XLA_FLAGS"] = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
sys.path.insert(0, str(Path(__file__).parent))

from replay_overhead import fill_memory, make_run

ENV = "HalfCheetah-v5"


def set_all_threads(cores: set[int]) -> None:
    """Move every thread of this process (JAX's and BLAS's pools included) to these cores:
    sched_setaffinity(0) alone moves the calling thread only."""
    for tid in os.listdir("/proc/self/task"):
        with contextlib.suppress(ProcessLookupError, PermissionError):  # a thread that ended
            os.sched_setaffinity(int(tid), cores)


class SB3Runner:
    def __init__(self, algo: str, warmup: int, jax_twin: bool = False) -> None:
        import numpy as np
        from stable_baselines3.common.logger import Logger
        from stable_baselines3.common.noise import NormalActionNoise

        from ermrl.training.envs import make_env

        if jax_twin:
            from sbx import DDPG, SAC, TD3
        else:
            import torch
            from stable_baselines3 import DDPG, SAC, TD3

            torch.set_num_threads(1)
        env = make_env(ENV, rescale=False)
        n = env.action_space.shape[0]
        kw = dict(learning_rate=1e-3, buffer_size=1_000_000, learning_starts=warmup,
                  batch_size=100, tau=0.005, gamma=0.99, train_freq=1, gradient_steps=1,
                  policy_kwargs=dict(net_arch=[256, 256]), seed=0, device="cpu", verbose=0)
        if algo == "sac":
            self.model = SAC("MlpPolicy", env, **kw)
        else:
            noise = NormalActionNoise(np.zeros(n), 0.1 * np.ones(n))
            cls = TD3 if algo == "td3" else DDPG
            self.model = cls("MlpPolicy", env, action_noise=noise, **kw)
        self.model.set_logger(Logger(None, []))  # else each learn() makes a folder in /tmp
        self.model.learn(warmup + 50)  # warm-up, then a few updates (not timed)

    def steps(self, n: int) -> float:
        start = time.perf_counter()
        self.model.learn(n, reset_num_timesteps=False)
        return time.perf_counter() - start


class ErmrlRunner:
    def __init__(self, algo: str, warmup: int, out: Path, erm: bool = False) -> None:
        self.run, self.t = make_run(algo, "erm" if erm else "uniform", out, warmup), 0
        for _ in range(warmup):
            self.run.engine.env_step(self.t)
            self.t += 1
        if erm:
            fill_memory(self.run, 25_000)
        self.steps(50)  # compile, not timed

    def steps(self, n: int) -> float:
        start, r = time.perf_counter(), self.run
        for _ in range(n):
            r.engine.step(self.t)
            self.t += 1
            if self.t % 1000 == 0:
                r.log_train(self.t)  # the real loop's logging, included in the cost
        return time.perf_counter() - start


class Placed:
    """A runner whose blocks run with the whole process on the given cores."""

    def __init__(self, runner: ErmrlRunner, cores: set[int]) -> None:
        self.runner, self.cores = runner, cores

    def steps(self, n: int) -> float:
        set_all_threads(self.cores)
        return self.runner.steps(n)


def race(runners: dict, blocks: int, block_steps: int) -> dict[str, float]:
    secs = dict.fromkeys(runners, 0.0)
    for _ in range(blocks):
        for k, r in runners.items():
            secs[k] += r.steps(block_steps)
    return {k: blocks * block_steps / s for k, s in secs.items()}


def paper_update(algo: str) -> tuple:  # type: ignore[type-arg]
    """What one loop update of `algo` takes at the paper's shapes (HalfCheetah's 17/6 dims, 2x256,
    batch 100): (agent, initial state, a random batch, an observation)."""
    import jax
    import numpy as np

    from ermrl.core.config import RunConfig
    from ermrl.core.types import Batch
    from ermrl.training.kinds import make_agent

    B, d, a = 100, 17, 6
    agent = make_agent(RunConfig(algo=algo), d, a)
    rng = np.random.default_rng(0)
    batch = Batch(*(x.astype(np.float32) for x in (
        rng.standard_normal((B, d)), rng.uniform(-1, 1, (B, a)), rng.standard_normal(B),
        rng.standard_normal((B, d)), np.zeros(B))))
    return agent, agent.init(jax.random.PRNGKey(0)), batch, np.zeros(d, np.float32)


def update_floor(algo: str, repeats: int) -> tuple[float, float]:
    """(ms of one ermrl update of `algo`, ms of the same update's matrix products alone), for
    SAC and DDPG (TD3's actor moves every other update, so its floor is not one call's).

    The update is the loop's call (Agent.train_step: the state donated, the next action's
    behaviour computed with it); the floor counts the update's matrix products only."""
    import jax
    import jax.numpy as jnp

    B, d, a, h = 100, 17, 6, 256
    agent, state, batch, obs = paper_update(algo)
    # SAC: actor 17-256-256-12 (mean and log std), two critics 23-256-256-1; DDPG: actor
    # 17-256-256-6, one critic.
    critics, out = (2, 2 * a) if algo == "sac" else (1, a)
    fwd_actor = [(B, d, h), (B, h, h), (B, h, out)]
    fwd_critic = [(B, d + a, h), (B, h, h), (B, h, 1)]
    bwd = lambda layers, dx_first: (  # noqa: E731
        [(k, m, n) for m, k, n in layers]  # dW = x^T @ dy
        + [(m, n, k) for i, (m, k, n) in enumerate(layers) if i > 0 or dx_first])  # dx = dy @ W^T
    shapes = (fwd_actor + critics * fwd_critic  # target: actor on s', the target critics
              + critics * fwd_critic + critics * bwd(fwd_critic, False)  # critic step
              + fwd_actor + critics * fwd_critic  # actor step forward
              + critics * [(m, n, k) for m, k, n in fwd_critic] + bwd(fwd_actor, False))  # backward
    mats = [(jnp.ones((m, k)), jnp.ones((k, n))) for m, k, n in shapes]

    @jax.jit
    def products(mats):  # type: ignore[no-untyped-def]
        return sum(jnp.sum(x @ w) for x, w in mats)

    def best(f) -> float:  # type: ignore[no-untyped-def]
        f()
        out = []
        for _ in range(repeats):
            t = time.perf_counter()
            for _ in range(100):
                f()
            out.append((time.perf_counter() - t) * 10)  # ms per call
        return min(out)

    holder = [state]

    def one_update() -> None:  # as the loop calls it: donated state, next behaviour included
        holder[0], m, _, behaviour = agent.train_step(holder[0], batch, obs)
        jax.block_until_ready((m, behaviour))

    return best(one_update), best(lambda: jax.block_until_ready(products(mats)))


def repeated(argv: list[str], n: int) -> int:
    """The whole benchmark n times, each in a fresh process, then the median of each ratio and
    its range over the processes: one process's ratios are steady block to block yet move by
    10% from one process to the next on a shared machine, so a ratio near a target is judged by
    the median of several."""
    import statistics
    import subprocess

    runs: list[dict[str, float]] = []
    for i in range(n):
        out = subprocess.run([sys.executable, __file__, *argv], check=True, text=True,
                             capture_output=True).stdout
        line = next(x for x in out.splitlines() if x.startswith("RESULT "))
        print(f"process {i + 1}/{n}: {line}", flush=True)
        runs.append({k: float(v) for k, v in (kv.split("=") for kv in line.split()[1:])})
    spread = " ".join(f"{k}={min(r[k] for r in runs):.2f}..{max(r[k] for r in runs):.2f}"
                      for k in runs[0] if k.endswith("_vs_sbx"))
    print(f"range over {n} processes: {spread}")
    print(f"RESULT processes={n} " + " ".join(
        f"{k}={statistics.median(r[k] for r in runs):.3f}" for k in runs[0] if k != "pinned")
          + f" pinned={int(runs[0]['pinned'])}")
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="fewer, shorter blocks (3-5 minutes)")
    p.add_argument("--unpinned", action="store_true", help="leave the process free on every core")
    p.add_argument("--repeat", type=int, default=1,
                   help="run the whole benchmark this many times, each in a fresh process, and "
                        "report the median ratios and their range")
    a = p.parse_args()
    if a.repeat > 1:
        return repeated([x for x in ("--quick", "--unpinned") if getattr(a, x[2:])], a.repeat)
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")  # as loop.run does
    all_cores = os.sched_getaffinity(0)
    one = {min(all_cores)}
    blocks, block_steps, warmup = (3, 200, 1000) if a.quick else (8, 500, 2000)
    ratios, rows = {}, []
    with tempfile.TemporaryDirectory() as tmp:
        for algo in ("sac", "td3", "ddpg"):
            set_all_threads(all_cores if a.unpinned else one)
            runners = {"sb3": SB3Runner(algo, warmup), "sbx": SB3Runner(algo, warmup, True),
                       "ermrl": ErmrlRunner(algo, warmup, Path(tmp) / algo)}
            if algo == "sac":
                runners["ermrl_erm"] = ErmrlRunner(algo, warmup, Path(tmp) / "erm", erm=True)
            sps = race(runners, blocks, block_steps)
            for peer in ("sb3", "sbx"):
                ratios[f"{algo}_vs_{peer}"] = sps["ermrl"] / sps[peer]
            rows.append((algo, sps))
            if algo == "sac":
                ratios["erm_overhead"] = sps["ermrl"] / sps["ermrl_erm"] - 1.0
                held = race({"pinned": Placed(runners["ermrl"], one),
                             "free": Placed(runners["ermrl"], all_cores)}, blocks, block_steps)
                ratios["pinning_gain"] = held["pinned"] / held["free"]
            for r in runners.values():
                if isinstance(r, ErmrlRunner):
                    r.run.close()
    set_all_threads(all_cores if a.unpinned else one)
    floors = {algo: update_floor(algo, 3 if a.quick else 7) for algo in ("sac", "ddpg")}
    where = "free on all cores" if a.unpinned else f"held to core {min(one)}"
    print(f"HalfCheetah-v5, 2x256, batch 100, one compute thread, {where}; {blocks} x "
          f"{block_steps} steps each")
    print(f"{'algo':>5} | {'SB3':>6} | {'sbx':>6} | {'ermrl':>6} | {'vs SB3':>6} | {'vs sbx':>6} | "
          f"{'ermrl --erm':>11}   (steps/s)")
    for algo, sps in rows:
        erm = f"{sps['ermrl_erm']:>11.0f}" if "ermrl_erm" in sps else f"{'':>11}"
        print(f"{algo:>5} | {sps['sb3']:>6.0f} | {sps['sbx']:>6.0f} | {sps['ermrl']:>6.0f} | "
              f"{sps['ermrl'] / sps['sb3']:>5.2f}x | {sps['ermrl'] / sps['sbx']:>5.2f}x | {erm}")
    for algo, (update_ms, floor_ms) in floors.items():
        print(f"{algo.upper()} update {update_ms:.2f} ms, its matrix products alone "
              f"{floor_ms:.2f} ms ({update_ms / floor_ms:.2f}x the floor)")
        ratios[f"floor_{algo}"] = update_ms / floor_ms
    print(f"ermrl SAC pinned / free: {ratios['pinning_gain']:.3f}")
    print("RESULT " + " ".join(f"{k}={v:.3f}" if k in ("erm_overhead", "pinning_gain")
                               else f"{k}={v:.2f}" for k, v in ratios.items())
          + f" pinned={int(not a.unpinned)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
