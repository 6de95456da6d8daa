"""The paper's Random row: the uniform random policy, evaluated on a run's schedule (no JAX)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ermrl.core import results
from ermrl.core.config import RunConfig, to_dict
from ermrl.core.folder import Folder
from ermrl.training.envs import env_dims, make_env
from ermrl.training.evaluate import episode_returns, evaluate


def run_random(cfg: RunConfig) -> Path:
    """The paper's Random row: the uniform random policy, evaluated on the usual schedule.

    Nothing learns, so no training steps are taken between evaluations. cfg has passed
    `checks.validate` (loop.run checks it)."""
    env = make_env(cfg.env, cfg.max_episode_steps)
    run_dir = cfg.run_dir()
    lock = results.create_run_dir(run_dir, cfg.overwrite)
    try:
        obs_dim, act_dim = env_dims(env)
        results.write_config(run_dir, to_dict(cfg), cfg.name, cfg.variant, obs_dim, act_dim)
        rng = np.random.default_rng(cfg.seed)
        env.reset(seed=cfg.seed + 100)
        log = results.CsvLog(Folder(run_dir), results.EVAL, results.eval_columns(cfg.eval_episodes))
        with log:
            for t in [*range(0, cfg.total_steps, cfg.eval_every), cfg.total_steps]:
                eps = evaluate(env, lambda o: rng.uniform(-1.0, 1.0, act_dim), cfg.eval_episodes)
                log.row(results.eval_row(t, episode_returns(eps), [len(e.rewards) for e in eps]))
        results.mark_done(run_dir)
    finally:  # the lock file went with the learners' runs but stayed behind in random ones
        lock.release()
    return run_dir
