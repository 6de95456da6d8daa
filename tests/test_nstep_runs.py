"""n-step returns in ermrl's own loop: a short TD3 run learns from n-step batches and resumes
digit for digit (the sums themselves: tests/unit/test_nstep.py; a bad --n-step: test_cli.py)."""

import numpy as np

from ermrl.core import results
from ermrl.replay import NStepReplay, ReplaySettings, make_replay
from ermrl.training import loop
from helpers import tiny
from test_reliability import resumes_alike


class Recording:
    """The run's own n-step replay, keeping the discounts of the batches it hands out."""

    def __init__(self, inner):
        self.inner, self.discounts = inner, []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def __len__(self):
        return len(self.inner)

    def sample(self, n, rng, progress):
        s = self.inner.sample(n, rng, progress)
        self.discounts.append(s.batch.discount)
        return s


def test_an_n_step_td3_run_trains_on_n_step_batches(tmp_path):
    cfg = tiny(tmp_path / "run", algo="td3", env="Pendulum-v1", total_steps=500, n_step=3)
    replay = Recording(make_replay("uniform", 3, 1, ReplaySettings.of(cfg)))
    assert isinstance(replay.inner, NStepReplay)
    run_dir = loop.run(cfg, replay=replay)
    assert results.is_done(run_dir)
    assert len(replay.discounts) == cfg.total_steps - cfg.warmup_steps
    d = np.concatenate(replay.discounts)
    # Pendulum never terminates; its 200-step time limit cuts the windows that cross it
    powers = 0.99 ** np.arange(1, 4, dtype=np.float32)
    assert np.unique(d).tolist() == sorted(powers.tolist())
    assert np.mean(d == powers[2]) > 0.9
    rows = results.read_csv(run_dir / results.TRAIN)
    assert all(np.isfinite(float(r["critic_loss"])) for r in rows if r["critic_loss"])


def test_an_n_step_erm_run_resumes_digit_for_digit(tmp_path):
    cfg = tiny(tmp_path / "erm", algo="td3", env="Pendulum-v1", replay="erm", explore="an2n",
               total_steps=900, n_step=3, checkpoint_every=400, keep_checkpoint=True)
    resumes_alike(cfg, last_checkpoint="800")


def test_learning_waits_for_the_first_n_step_transition_after_a_short_warmup(tmp_path):
    """With n 5 and a warm-up of 2 steps the replay is empty until step 4, when the first window
    of 5 rewards is full: updates start there, not before (they once drew from nothing)."""
    cfg = tiny(tmp_path / "run", algo="td3", env="Pendulum-v1", total_steps=300, n_step=5,
               warmup_steps=2)
    replay = Recording(make_replay("uniform", 3, 1, ReplaySettings.of(cfg)))
    assert results.is_done(loop.run(cfg, replay=replay))
    assert len(replay.discounts) == cfg.total_steps - (cfg.n_step - 1)
