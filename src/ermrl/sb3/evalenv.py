"""AN2N's evaluation env, where dilemma states come from: the user's, a faithful copy of the
training env, or a refusal at construction.

A copy is faithful when gymnasium can rebuild every wrapper from the training env's spec: each
wrapper that records its constructor arguments (gymnasium's `RecordConstructorArgs`) is in
`spec.additional_wrappers` with them, and `gym.make(spec)` applies them again, as SB3's
`make_vec_env` applied them. SB3's `Monitor` only counts episodes and is left out. Any other
wrapper without its arguments (a user's own, sb3-contrib's TimeFeatureWrapper) would be dropped,
and the copy would score dilemma states on other observations or another reward than the
critic learns: that is refused, naming the wrapper.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import gymnasium as gym
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor

from ermrl.sb3.options import OptionError

HOW = ("pass eval_env= (an env, an env id, or a function that makes one, wrapped as the "
       "training env is)")
MONITOR = f"{Monitor.__module__}:{Monitor.__name__}"
EvalEnv = gym.Env | str | Callable[[], gym.Env] | None


def check_eval_env(owner: str, eval_env: Any) -> None:
    """What can be refused before the training env is known."""
    if isinstance(eval_env, VecEnv):
        raise OptionError(f"{owner}: eval_env must be one gymnasium env (or an env id, or a "
                          "function that makes one), not a VecEnv")
    if not (eval_env is None or isinstance(eval_env, gym.Env | str) or callable(eval_env)):
        raise OptionError(f"{owner}: eval_env must be a gymnasium env, an env id or a function "
                          f"that makes one, got {eval_env!r}")


def copy_of(owner: str, train_env: VecEnv | None) -> gym.Env:
    """The training env rebuilt from its spec, or the one-line refusal that says why not."""
    if train_env is None:
        raise OptionError(f"{owner} has no training env to copy into its evaluation env: {HOW}")
    venv = train_env
    while isinstance(venv, VecEnvWrapper):
        if not isinstance(venv, VecMonitor):
            raise OptionError(f"{owner} cannot copy the training env's {type(venv).__name__} "
                              f"into its evaluation env (one gymnasium env): {HOW}")
        venv = venv.venv
    spec = train_env.get_attr("spec")[0]
    if spec is None:
        raise OptionError(f"{owner} cannot copy the training env for its evaluation env: it "
                          f"has no spec (it was not made by gym.make); {HOW}")
    for w in spec.additional_wrappers:
        if w.kwargs is None and w.entry_point != MONITOR:
            raise OptionError(
                f"{owner} cannot copy the training env's wrapper {w.name} ({w.entry_point}) into "
                "its evaluation env: the wrapper did not record its constructor arguments "
                f"(gymnasium.utils.RecordConstructorArgs); {HOW}")
    keep = tuple(w for w in spec.additional_wrappers if w.entry_point != MONITOR)
    try:
        return gym.make(dataclasses.replace(spec, additional_wrappers=keep))
    except Exception as e:  # a wrapper whose recorded arguments do not rebuild it
        raise OptionError(f"{owner} could not rebuild the training env for its evaluation env "
                          f"({type(e).__name__}: {e}); {HOW}") from None


def evaluation_env(owner: str, eval_env: EvalEnv, train_env: VecEnv | None,
                   observation_space: gym.Space, action_space: gym.Space) -> gym.Env:
    """The env AN2N evaluates on, checked against the model's spaces."""
    if isinstance(eval_env, str):
        env = gym.make(eval_env)
    elif eval_env is None:
        env = copy_of(owner, train_env)
    elif isinstance(eval_env, gym.Env):
        env = eval_env
    else:
        env = eval_env()
        if not isinstance(env, gym.Env) or isinstance(env, VecEnv):
            raise OptionError(f"{owner}: eval_env() must return one gymnasium env, got {env!r}")
    for what, got, want in (("observations", env.observation_space, observation_space),
                            ("actions", env.action_space, action_space)):
        if got.shape != want.shape:
            raise OptionError(f"{owner}: the evaluation env's {what} have shape {got.shape}, "
                              f"the model's {want.shape}; {HOW}")
    return env
