"""Fixed-capacity float32 ring storage, addressed by recency rank (0 = newest).

Samplers never see ring slots: they return recency ranks in [0, len), and `slots()` maps them.
That keeps wrap-around in one line here (spec section 9.3).
"""

from __future__ import annotations

import numpy as np

from ermrl.types import Batch


class Storage:
    """Ring arrays for (obs, action, reward, next_obs, terminated)."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity must be positive, got {capacity}")
        self.capacity = capacity
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros((capacity, act_dim), np.float32)
        self.reward = np.zeros((capacity,), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.terminated = np.zeros((capacity,), np.float32)
        self.ptr = 0  # next slot to write
        self.count = 0  # transitions ever added

    def __len__(self) -> int:
        return min(self.count, self.capacity)

    def add(
        self, obs: np.ndarray, action: np.ndarray, reward: float, next_obs: np.ndarray,
        terminated: bool,
    ) -> None:
        i = self.ptr
        self.obs[i] = obs
        self.action[i] = action
        self.reward[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = float(terminated)
        self.ptr = (i + 1) % self.capacity
        self.count += 1

    def state(self) -> dict:
        """What a checkpoint needs: the filled rows (in slot order) and the two counters."""
        n = len(self)
        return {"obs": self.obs[:n], "action": self.action[:n], "reward": self.reward[:n],
                "next_obs": self.next_obs[:n], "terminated": self.terminated[:n],
                "ptr": self.ptr, "count": self.count}

    def restore(self, s: dict) -> None:
        n = len(s["reward"])
        for k in ("obs", "action", "reward", "next_obs", "terminated"):
            getattr(self, k)[:n] = s[k]
        self.ptr, self.count = int(s["ptr"]), int(s["count"])

    def slots(self, ranks: np.ndarray) -> np.ndarray:
        """Ring slot of each recency rank (0 = newest, len-1 = oldest)."""
        return (self.ptr - 1 - ranks) % self.capacity

    def gather(self, ranks: np.ndarray) -> Batch:
        return self.gather_slots(self.slots(ranks))

    def gather_slots(self, s: np.ndarray) -> Batch:
        return Batch(self.obs[s], self.action[s], self.reward[s], self.next_obs[s],
                     self.terminated[s])
