"""Learning tests: each algorithm must solve Pendulum-v1 within 15,000 steps (fixed seeds)."""

import csv

import pytest

from ermrl import loop
from ermrl.config import RunConfig

THRESHOLD = -300.0


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac"])
def test_pendulum(tmp_path, algo):
    cfg = RunConfig(algo=algo, env="Pendulum-v1", total_steps=15_000, warmup_steps=1000,
                    eval_every=5000, eval_episodes=10, seed=0, out=tmp_path / algo,
                    progress=False)
    rows = list(csv.DictReader((loop.run(cfg) / "eval.csv").open()))
    final = float(rows[-1]["mean_return"])
    assert float(rows[0]["mean_return"]) < -900  # the untrained policy is bad
    assert final >= THRESHOLD, f"{algo}: final mean eval return {final:.1f} < {THRESHOLD}"
