"""A user's own env, for the 'module:Class' and 'module:EnvId' forms of --env.

A point on a line that should move to 0; actions in [0, 2] (asymmetric, so ermrl must rescale).
Importing this module registers it as 'PointLine-v0'.
"""

import gymnasium as gym
import numpy as np


class PointLine(gym.Env):
    observation_space = gym.spaces.Box(-10.0, 10.0, (2,), np.float32)
    action_space = gym.spaces.Box(0.0, 2.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x, self.t = float(self.np_random.uniform(-3, 3)), 0
        return np.array([self.x, 0.0], np.float32), {}

    def step(self, action):
        self.x = float(np.clip(self.x + (float(action[0]) - 1.0), -10, 10))
        self.t += 1
        obs = np.array([self.x, self.t / 50], np.float32)
        return obs, -abs(self.x), False, self.t >= 50, {}


gym.register("PointLine-v0", entry_point=PointLine, max_episode_steps=50)


class Exploding(PointLine):
    """Raises on its 30th step: a run that fails, for the sweep's failure handling."""

    def step(self, action):
        if self.t >= 29:
            raise RuntimeError("the env exploded on purpose")
        return super().step(action)


class HugeReward(PointLine):
    """From its 400th step on, rewards of -1e38: the critic's loss overflows to inf, as with an
    env whose reward scale is badly wrong."""

    def step(self, action):
        self.total = getattr(self, "total", 0) + 1
        obs, reward, terminated, truncated, info = super().step(action)
        return obs, -1e38 if self.total > 400 else reward, terminated, truncated, info


class DiesOnce(PointLine):
    """SIGKILLs its own process on its 700th step, once (a marker file in $ERMRL_TEST_MARKER
    remembers): a worker that dies mid-run, like one the OOM killer takes."""

    def step(self, action):
        import os
        import signal
        from pathlib import Path

        self.total = getattr(self, "total", 0) + 1
        marker = Path(os.environ["ERMRL_TEST_MARKER"])
        if self.total == 700 and not marker.exists():
            marker.write_text("died")
            os.kill(os.getpid(), signal.SIGKILL)
        return super().step(action)
