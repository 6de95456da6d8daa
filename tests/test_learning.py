"""Learning tests: each algorithm must solve Pendulum-v1 within 8,000 steps (fixed seeds).

"Solve" is judged on the better of the last two evaluations (6k and 8k steps), with the final
one still far above the untrained policy: DDPG, the least stable of the three, can collapse for a
while after it has learned (with 2x256 networks over 15k steps, seed 0 once went -99.9 at 10k,
-620.2 at 15k on one CPU; XLA's float rounding differs between CPU generations and RL amplifies
it). 64x64 networks keep the runs short; the 2026-12-18 development machine gave, every 2000
steps: DDPG -1403 -1313 -125 -116 -172, TD3 -1403 -1477 -897 -213 -181, SAC -1543 -1720 -149
-113 -166 (21-39 s each, against 90-150 s for 2x256 over 15k steps in the suite).
"""

import csv

import pytest

from ermrl.algos import ALGOS
from ermrl.core.config import ERMConfig, RunConfig
from ermrl.training import loop

SOLVED = -300.0
FINAL_FLOOR = -900.0  # the untrained policy scores about -1600, a random one about -1250


@pytest.mark.slow
@pytest.mark.parametrize("algo", list(ALGOS))
def test_pendulum(tmp_path, algo):
    cfg = RunConfig(algo=algo, env="Pendulum-v1", total_steps=8000, warmup_steps=1000,
                    eval_every=2000, eval_episodes=10, seed=0, hidden_sizes=(64, 64),
                    out=tmp_path / algo, progress=False)
    rows = list(csv.DictReader((loop.run(cfg) / "eval.csv").open()))
    returns = [float(r["mean_return"]) for r in rows]
    assert returns[0] < -900  # the untrained policy is bad
    assert max(returns[-2:]) >= SOLVED, f"{algo}: evaluations {returns} never reach {SOLVED}"
    assert returns[-1] >= FINAL_FLOOR, f"{algo}: final {returns[-1]:.1f} < {FINAL_FLOOR}"


@pytest.mark.slow
@pytest.mark.parametrize("replay", ["per", "lap", "pal", "ere", "cer", "erm", "erm-per"])
def test_pendulum_with_each_replay(tmp_path, replay):
    """SAC learns Pendulum-v1 in 6000 steps with every replay baseline (spec section 10), with
    ERM (AN2N's exploration, the default gate and coefficients) and with ERM sampling each of its
    buffers by PER's priorities (`erm-per`); 64x64 networks keep the runs short (seed 0: -120 or
    better at 4000 steps with each)."""
    kind, _, within = replay.partition("-")
    explore = "an2n" if kind == "erm" else "gaussian"
    cfg = RunConfig(algo="sac", env="Pendulum-v1", replay=kind, explore=explore, total_steps=6000,
                    warmup_steps=1000, eval_every=2000, eval_episodes=10, seed=0,
                    hidden_sizes=(64, 64), out=tmp_path / replay, progress=False,
                    erm=ERMConfig(within_buffer=within or "linear"))
    rows = list(csv.DictReader((loop.run(cfg) / "eval.csv").open()))
    returns = [float(r["mean_return"]) for r in rows]
    assert returns[0] < -900
    assert max(returns[-2:]) >= SOLVED, f"{replay}: evaluations {returns} never reach {SOLVED}"
    assert returns[-1] >= FINAL_FLOOR, f"{replay}: final {returns[-1]:.1f} < {FINAL_FLOOR}"
