"""Deterministic evaluation: K episodes, no exploration noise, on the separate eval env."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np

from ermrl.explore.dilemma import Episode

Policy = Callable[[np.ndarray], np.ndarray]


def run_episode(env: gym.Env, policy: Policy) -> Episode:
    obs, _ = env.reset()
    states, actions, rewards = [], [], []
    while True:
        action = np.asarray(policy(obs), np.float32)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        states.append(obs)
        actions.append(action)
        rewards.append(float(reward))
        obs = next_obs
        if terminated or truncated:
            return Episode(np.asarray(states, np.float32), np.asarray(actions, np.float32),
                           np.asarray(rewards, np.float64), bool(terminated), bool(truncated),
                           np.asarray(obs, np.float32))


def evaluate(env: gym.Env, policy: Policy, episodes: int) -> list[Episode]:
    """Roll out `episodes` episodes; the env's RNG continues from its first seeded reset."""
    return [run_episode(env, policy) for _ in range(episodes)]


def episode_returns(episodes: list[Episode]) -> np.ndarray:
    return np.array([float(np.sum(ep.rewards)) for ep in episodes])
