"""t/T for ermrl's buffers from learn(), under algorithms ermrl did not write.

ERM's key fraction and ERE's window follow t/T. ermrl's own SB3 algorithms tell their buffer
t/T before every update; SB3's or sbx's `TD3`/`SAC` cannot, so a buffer under them counts its
transitions against a T of its own. Typed by hand (`replay_buffer_kwargs=dict(total_timesteps=
N)`), that T drifts from learn()'s as soon as one of the two numbers changes (RL Zoo's `-n`
overrides `n_timesteps`, not the buffer's kwargs), and the schedule is silently stretched or
cut. With `total_timesteps="learn"` and this callback, t/T is the model's own, as under
ermrl's algorithms:

    TD3("MlpPolicy", env, replay_buffer_class=EREReplayBuffer,
        replay_buffer_kwargs=dict(total_timesteps="learn")).learn(N, callback=LearnSchedule())

RL Zoo: `callback: ermrl.sb3.schedule.LearnSchedule` in the hyperparameter file.
"""

from __future__ import annotations

import warnings
from typing import cast

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from ermrl.sb3.adapter import LEARN, ErmrlReplayBuffer


class LearnSchedule(BaseCallback):
    """Sets the model's ermrl buffer's t/T to num_timesteps / learn()'s T at every env step."""

    buffer: ErmrlReplayBuffer | None = None

    def _on_training_start(self) -> None:
        buffer = getattr(self.model, "replay_buffer", None)
        self.buffer = buffer if isinstance(buffer, ErmrlReplayBuffer) else None
        if self.buffer is None:
            return
        # learn()'s T, plus the steps already made when it continues (reset_num_timesteps=False)
        total = self.model._total_timesteps
        typed = self.buffer.total_timesteps
        if typed not in (None, LEARN, total):
            warnings.warn(f"{type(buffer).__name__}: total_timesteps={typed} replaced by "
                          f"learn()'s {total}; the schedule follows learn()", UserWarning,
                          stacklevel=2)
        self.buffer.start_learning(cast(OffPolicyAlgorithm, self.model).learning_starts, total)

    def _on_step(self) -> bool:
        # The value ermrl's algorithms give at their next update: SB3 updates its own
        # progress only after the callbacks of this step.
        if self.buffer is not None:
            self.buffer.progress = self.model.num_timesteps / self.model._total_timesteps
        return True
