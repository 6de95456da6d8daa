"""Start-up: what a short run costs before it learns anything, ermrl against sbx and
Stable-Baselines3, side by side in one run.

Each repetition starts fresh processes, interleaved so that machine noise hits all alike:
`import ml_dtypes` and `import jax` alone (the floor every JAX process pays), then a 400-step
TD3 run on Pendulum-v1 (200 warm-up steps, 2x64 networks, batch 100) by `ermrl train` (with its
compilation cache, warm after the first repetition), by sbx and by SB3. The first repetition
only warms the caches and is not counted. Wall seconds per process, medians.

    python benchmarks/startup.py [--reps 4]

Needs the bench extra for the peers (they are skipped, and said so, without it). Last line:
RESULT ml_dtypes=VERSION import_ml_dtypes=S import_jax=S ermrl=S sbx=S sb3=S
       ermrl_vs_sbx=.. ermrl_vs_sb3=.. (ratios of wall time: below 1, ermrl starts faster)
"""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

STEPS, WARMUP, NET = 400, 200, [64, 64]
PEER = """
import sys
import numpy as np
from stable_baselines3.common.noise import NormalActionNoise
from {module} import TD3
model = TD3("MlpPolicy", "Pendulum-v1", learning_starts={warmup}, batch_size=100, seed=0,
            learning_rate=1e-3, policy_kwargs=dict(net_arch={net}),
            action_noise=NormalActionNoise(np.zeros(1), 0.1 * np.ones(1)))
model.learn({steps})
"""


def timed(cmd: list[str]) -> float:
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd[:4])} ... failed:\n{p.stderr[-2000:]}")
    return time.perf_counter() - t


def contenders(tmp: Path) -> dict[str, list[str] | None]:
    py = sys.executable
    ermrl = [py, "-m", "ermrl.cli", "train", "--algo", "td3", "--env", "Pendulum-v1",
             "--total-steps", str(STEPS), "--warmup-steps", str(WARMUP), "--eval-every",
             str(STEPS), "--eval-episodes", "1", "--hidden-sizes", *map(str, NET),
             "--no-progress", "--overwrite", "--out", str(tmp / "ermrl")]

    def peer(module: str) -> list[str] | None:
        if importlib.util.find_spec(module) is None:
            print(f"{module} is not installed: skipped (pip install 'ermrl[bench]')")
            return None
        return [py, "-c", PEER.format(module=module, warmup=WARMUP, net=NET, steps=STEPS)]

    return {"import_ml_dtypes": [py, "-c", "import ml_dtypes"],
            "import_jax": [py, "-c", "import jax"], "ermrl": ermrl,
            "sbx": peer("sbx"), "sb3": peer("stable_baselines3")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=4, help="counted repetitions (after a warm one)")
    a = ap.parse_args(argv)
    if a.reps < 1:
        ap.error("--reps must be at least 1")
    with tempfile.TemporaryDirectory() as tmp:
        cmds = {k: v for k, v in contenders(Path(tmp)).items() if v is not None}
        times: dict[str, list[float]] = {k: [] for k in cmds}
        for rep in range(a.reps + 1):
            for name, cmd in cmds.items():
                t = timed(cmd)
                if rep:
                    times[name].append(t)
    med = {k: statistics.median(v) for k, v in times.items()}
    for k, v in times.items():
        print(f"{k:17s} median {med[k]:6.2f} s  (range {min(v):.2f}-{max(v):.2f}, {len(v)} runs)")
    fields = [f"ml_dtypes={importlib.metadata.version('ml_dtypes')}",
              *(f"{k}={v:.2f}" for k, v in med.items()),
              *(f"ermrl_vs_{p}={med['ermrl'] / med[p]:.2f}" for p in ("sbx", "sb3") if p in med)]
    print("RESULT " + " ".join(fields))
    return 0


if __name__ == "__main__":
    sys.exit(main())
