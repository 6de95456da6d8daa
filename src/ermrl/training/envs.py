"""Make gymnasium envs for continuous control, with actions in [-1, 1] and MuJoCo kept quiet.

Accepted ids: a registered id ("Hopper-v5"), "module:EnvId" (importing the module registers it) and
"module:Class" (a gymnasium.Env subclass, built with no arguments). Importing a module runs its
code: an id read from a run folder (resume, evaluate) is imported only on the user's word
(`check_import`, the commands' --allow-import), never by the report.
"""

from __future__ import annotations

import importlib
import logging
from typing import Any, cast

import gymnasium as gym
import numpy as np

from ermrl.core.errors import ConfigError, EnvError

log = logging.getLogger("ermrl.mujoco")


def _quiet_mujoco() -> None:
    """Route MuJoCo warnings to logging instead of stderr and ./MUJOCO_LOG.TXT.

    mujoco 4.x warns that HalfCheetah's 'settotalmass' is deprecated on every load and appends the
    warning to MUJOCO_LOG.TXT in the working directory; the callback replaces both.
    """
    try:
        import mujoco
    except ImportError:
        return
    mujoco.set_mju_user_warning(lambda msg: log.debug("mujoco: %s", msg))


def imported_module(env_id: str) -> str | None:
    """The module a 'module:Name' id imports; None for a registered id."""
    return env_id.partition(":")[0] if ":" in env_id else None


def check_import(env_id: str, allowed: tuple[str, ...], where: str) -> None:
    """An env id from a file ermrl did not just write (a run folder's config.json) names code to
    import: refuse unless the user allowed that module for this command (--allow-import)."""
    module = imported_module(env_id)
    if module is not None and module not in allowed:
        raise ConfigError(f"{where} names the env {env_id!r}, which would import the module "
                          f"{module!r} and run its code; ermrl imports a run folder's code only "
                          f"on your word: add --allow-import {module} if you trust it")


def _resolve(env_id: str, render_mode: str | None = None) -> gym.Env | str:
    """Import the module of 'module:Name'; return an env (Class) or the id to gym.make."""
    module_name, _, name = env_id.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise EnvError(f"cannot import module '{module_name}' of env '{env_id}': {e}") from None
    obj = getattr(module, name, None)
    if isinstance(obj, type) and issubclass(obj, gym.Env):
        if render_mode is None:
            return obj()
        try:
            return cast(Any, obj)(render_mode=render_mode)  # gym.Env's own takes none
        except TypeError:
            raise EnvError(f"env class '{env_id}' takes no render_mode argument, so it cannot "
                           "be filmed") from None
    return name


def make_env(env_id: str, max_episode_steps: int | None = None, rescale: bool = True,
             render_mode: str | None = None, size: int | None = None) -> gym.Env:
    """Build the env, check it is continuous control, and rescale actions to [-1, 1]."""
    _quiet_mujoco()
    target: gym.Env | str = _resolve(env_id, render_mode) if ":" in env_id else env_id
    if isinstance(target, gym.Env):
        env = target
        if max_episode_steps is not None:
            env = gym.wrappers.TimeLimit(env, max_episode_steps)
    else:
        try:
            render: dict[str, Any] = {} if render_mode is None else {"render_mode": render_mode}
            frame: dict[str, Any] = {} if size is None else {"width": size, "height": size}
            try:  # MuJoCo envs take a frame size; others (classic control) do not
                env = gym.make(target, max_episode_steps=max_episode_steps, **render, **frame)
            except TypeError:
                env = gym.make(target, max_episode_steps=max_episode_steps, **render)
        except gym.error.Error as e:
            raise EnvError(f"unknown environment '{env_id}' ({e}); list the registered ids with "
                           "python -c 'import gymnasium; gymnasium.pprint_registry()'") from None
        except ImportError as e:
            raise EnvError(f"environment '{env_id}' needs a missing package: {e}") from None
    check_spaces(env, env_id)
    low, high = box(env.action_space).low, box(env.action_space).high
    if rescale and not (np.all(low == -1.0) and np.all(high == 1.0)):
        env = gym.wrappers.RescaleAction(env, np.float32(-1.0), np.float32(1.0))
    return env


def check_spaces(env: gym.Env, env_id: str) -> None:
    space = env.action_space
    if not isinstance(space, gym.spaces.Box):
        raise EnvError(f"environment '{env_id}' has a {type(space).__name__} action space; ermrl "
                       "needs continuous (Box) actions: DDPG, TD3 and SAC do not apply")
    if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        raise EnvError(f"environment '{env_id}' has unbounded actions; wrap it with "
                       "gymnasium.wrappers.ClipAction or give it finite bounds")
    obs = env.observation_space
    if not isinstance(obs, gym.spaces.Box) or len(obs.shape) != 1:
        raise EnvError(f"environment '{env_id}' has observation space {obs}; ermrl needs a flat "
                       "Box (use gymnasium.wrappers.FlattenObservation)")


def box(space: gym.Space) -> gym.spaces.Box:
    """A space check_spaces found to be a Box, as one."""
    assert isinstance(space, gym.spaces.Box)
    return space


def env_dims(env: gym.Env) -> tuple[int, int]:
    return box(env.observation_space).shape[0], box(env.action_space).shape[0]


def action_bounds(env: gym.Env) -> tuple[list[float], list[float]]:
    """The env's own action box (before rescaling to [-1, 1]), for exporting the policy."""
    inner = env.env if isinstance(env, gym.wrappers.RescaleAction) else env
    space = box(inner.action_space)
    return space.low.tolist(), space.high.tolist()
