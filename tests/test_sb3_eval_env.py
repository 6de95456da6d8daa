"""AN2N's evaluation env (ermrl.sb3.evalenv): the user's, a faithful copy of the training env, or
a one-line refusal at construction that names the wrapper it cannot copy."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from ermrl.sb3 import ERMSAC, ERMTD3

torch.set_num_threads(1)


class Appended(gym.ObservationWrapper):
    """A user's wrapper that changes the observation (3 -> 4) and records no arguments."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)

    def observation(self, obs):
        return np.append(obs, 1.0).astype(np.float32)


class Hundredth(gym.RewardWrapper):
    """A user's reward scaling that records no arguments."""

    def reward(self, reward):
        return reward / 100


def small() -> dict:
    return dict(learning_starts=100, seed=0, policy_kwargs=dict(net_arch=[16, 16]),
                eval_every=200, eval_episodes=1)


def evaluated_rewards(model, steps: int = 250) -> np.ndarray:
    """Every reward of the evaluation episodes the explorer scored during `learn(steps)`."""
    seen = []
    real = model.explorer.observe_evaluation
    model.explorer.observe_evaluation = lambda eps, *a: (seen.extend(eps), real(eps, *a))[1]
    model.learn(steps)
    assert seen, "no evaluation round ran"
    return np.concatenate([ep.rewards for ep in seen])


@pytest.mark.parametrize("wrapper", [Appended, Hundredth])
def test_a_wrapper_that_cannot_be_copied_is_refused_at_construction(wrapper):
    with pytest.raises(ValueError) as e:
        ERMTD3("MlpPolicy", wrapper(gym.make("Pendulum-v1")), **small())
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"ERMTD3 cannot copy the training env's wrapper {wrapper.__name__} "
                          f"({__name__}:{wrapper.__name__})")
    assert "pass eval_env=" in msg


def test_an_observation_wrapper_trains_with_an_eval_env_factory():
    model = ERMTD3("MlpPolicy", Appended(gym.make("Pendulum-v1")),
                   eval_env=lambda: Appended(gym.make("Pendulum-v1")), **small())
    model.learn(250)  # past the first evaluation round (step 200)
    assert len(model.explorer.memory) == 100 and model.explorer.memory.cols.shape[0] == 4


def test_dilemma_states_are_scored_on_the_wrapped_reward():
    """Pendulum's reward per step is in [-16.3, 0]; the training env's is a hundredth of it, and
    so must be the evaluation episodes' that AN2N scores."""
    model = ERMSAC("MlpPolicy", Hundredth(gym.make("Pendulum-v1")),
                   eval_env=Hundredth(gym.make("Pendulum-v1")), **small())
    rewards = evaluated_rewards(model)
    assert rewards.min() >= -0.17 and rewards.min() < -0.01


def test_a_wrapper_that_records_its_arguments_is_copied():
    """gymnasium's TransformReward records its function: the copy applies it too."""
    env = gym.wrappers.TransformReward(gym.make("Pendulum-v1"), lambda r: r / 100)
    rewards = evaluated_rewards(ERMTD3("MlpPolicy", env, **small()))
    assert rewards.min() >= -0.17 and rewards.min() < -0.01


def test_time_feature_wrapper_is_refused_without_an_eval_env():
    contrib = pytest.importorskip("sb3_contrib.common.wrappers")
    with pytest.raises(ValueError, match=r"wrapper TimeFeatureWrapper .* pass eval_env="):
        ERMTD3("MlpPolicy", contrib.TimeFeatureWrapper(gym.make("Pendulum-v1")), **small())


@pytest.mark.parametrize("eval_env, message", [
    (lambda: gym.make("Pendulum-v1"),
     "ERMTD3: the evaluation env's observations have shape (3,), the model's (4,); pass eval_env="),
    (lambda: 3, "ERMTD3: eval_env() must return one gymnasium env, got 3"),
    (3, "ERMTD3: eval_env must be a gymnasium env, an env id or a function that makes one, got 3"),
])
def test_an_eval_env_that_does_not_fit_is_refused(eval_env, message):
    with pytest.raises(ValueError) as e:
        ERMTD3("MlpPolicy", Appended(gym.make("Pendulum-v1")), eval_env=eval_env, **small())
    assert str(e.value).startswith(message)


def test_a_vec_env_wrapper_is_refused_without_an_eval_env():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecFrameStack

    with pytest.raises(ValueError, match="cannot copy the training env's VecFrameStack"):
        ERMTD3("MlpPolicy", VecFrameStack(make_vec_env("Pendulum-v1"), 2), **small())
