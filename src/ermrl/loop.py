"""The one interaction / update loop (spec section 6): `run(cfg) -> run_dir`.

(Named loop.py, not train.py, so that the package-level function `ermrl.train` is not shadowed by
a submodule of the same name once imported.)
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from threadpoolctl import threadpool_limits

from ermrl import results
from ermrl.algos import make_agent
from ermrl.config import RunConfig, to_dict, validate
from ermrl.envs import action_bounds, env_dims, make_env
from ermrl.errors import ConfigError
from ermrl.evaluate import episode_returns, evaluate
from ermrl.explore import AN2N, make_explorer
from ermrl.policy import FILENAME, save_policy
from ermrl.progress import Progress
from ermrl.replay import DualReplay, make_replay


def _tensorboard(cfg: RunConfig, run_dir: Path) -> Any:
    if not cfg.tensorboard:
        return None
    from tensorboardX import SummaryWriter

    return SummaryWriter(str(run_dir / "tb"))


class Run:
    """Everything one run holds: envs, agent state, replay, exploration, logs."""

    def __init__(self, cfg: RunConfig) -> None:
        validate(cfg)
        if cfg.tensorboard:
            try:
                import tensorboardX  # noqa: F401
            except ImportError:
                raise ConfigError("--tensorboard needs the tensorboard extra: "
                                  "pip install 'ermrl[tensorboard]'") from None
        self.cfg = cfg
        self.env = make_env(cfg.env, cfg.max_episode_steps)
        self.eval_env = make_env(cfg.env, cfg.max_episode_steps)
        self.run_dir = cfg.run_dir()
        results.create_run_dir(self.run_dir, cfg.overwrite)  # only once every check has passed
        obs_dim, self.act_dim = env_dims(self.env)
        self.agent = make_agent(cfg, obs_dim, self.act_dim)
        self.replay = make_replay(cfg, obs_dim, self.act_dim)
        self.explorer = make_explorer(cfg.explore, cfg.an2n, cfg.erm, cfg.expl_noise, obs_dim,
                                      self.agent.stochastic, cfg.gamma)
        self.rng = np.random.default_rng(cfg.seed)
        self.state = self.agent.init(jax.random.PRNGKey(cfg.seed))
        self.obs, _ = self.env.reset(seed=cfg.seed)
        self.eval_env.reset(seed=cfg.seed + 100)
        info = {"config": to_dict(cfg), "versions": results.versions(),
                "env": {"obs_dim": obs_dim, "act_dim": self.act_dim}}
        results.write_json_atomic(self.run_dir / results.CONFIG, info)
        self.eval_log = results.CsvLog(self.run_dir / results.EVAL, self._eval_columns())
        self.train_log = results.CsvLog(self.run_dir / results.TRAIN, self._train_columns())
        self.tb = _tensorboard(cfg, self.run_dir)
        self.window: dict[str, Any] = {"metrics": [], "key_batch": [], "key_gen": 0, "sims": [],
                                       "returns": [], "t0": time.perf_counter(), "t_start": 0}
        self.episodes, self.ep_return, self.last_eval = 0, 0.0, float("nan")

    def _eval_columns(self) -> list[str]:
        per_episode = [f"return_{i}" for i in range(self.cfg.eval_episodes)]
        return ["step", "mean_return", "std_return", "mean_length", *per_episode]

    def _train_columns(self) -> list[str]:
        cols = ["step", "episodes", "episode_return", "steps_per_sec", *self.agent.metric_names]
        if isinstance(self.explorer, AN2N):
            cols += ["key_fraction_generated", "dilemma_size", "sim_mean", "sim_max"]
        if isinstance(self.replay, DualReplay):
            cols += ["key_fraction_batch", "key_buffer_size", "non_key_buffer_size"]
        return cols

    # -- evaluation ------------------------------------------------------------------------------
    def evaluate(self, t: int, observe: bool = True) -> None:
        agent, state = self.agent, self.state
        episodes = evaluate(self.eval_env, lambda o: np.asarray(agent.act(state, o)),
                            self.cfg.eval_episodes)
        rets = episode_returns(episodes)
        self.last_eval = float(rets.mean())
        row = {"step": t, "mean_return": float(rets.mean()), "std_return": float(rets.std()),
               "mean_length": float(np.mean([len(ep.rewards) for ep in episodes]))}
        row.update({f"return_{i}": float(r) for i, r in enumerate(rets)})
        self.eval_log.row(row)
        if self.tb is not None:
            self.tb.add_scalar("eval/mean_return", row["mean_return"], t)
        if observe and isinstance(self.explorer, AN2N):
            def value(s: np.ndarray) -> np.ndarray:
                return np.asarray(agent.q(state, s, agent.act(state, s)))

            def q(s: np.ndarray, a: np.ndarray) -> np.ndarray:
                return np.asarray(agent.q(state, s, a))

            self.explorer.observe_evaluation(episodes, value, q)

    # -- one environment step and one update -----------------------------------------------------
    def act(self, t: int) -> tuple[np.ndarray, bool]:
        if t < self.cfg.warmup_steps:  # uniform random warm-up, never key (spec A12)
            return self.rng.uniform(-1.0, 1.0, self.act_dim), False
        loc, scale = jax.device_get(self.agent.behaviour(self.state, jnp.asarray(self.obs)))
        action, key = self.explorer(self.obs, loc, scale, self.rng, t / self.cfg.total_steps)
        if isinstance(self.explorer, AN2N):
            self.window["sims"].append(self.explorer.last_sim)
        return action, key

    def env_step(self, t: int) -> None:
        action, key = self.act(t)
        next_obs, reward, terminated, truncated, _ = self.env.step(action.astype(np.float32))
        # Truncation stores the real final observation and terminated = 0, so it bootstraps.
        self.replay.add(self.obs, action, float(reward), next_obs, bool(terminated), key=key)
        self.window["key_gen"] += int(key)
        self.ep_return += float(reward)
        self.obs = next_obs
        if terminated or truncated:
            self.window["returns"].append(self.ep_return)
            self.episodes, self.ep_return = self.episodes + 1, 0.0
            self.obs, _ = self.env.reset()

    def update(self, t: int) -> None:
        batch, from_key = self.replay.sample(self.cfg.batch_size, self.rng,
                                             t / self.cfg.total_steps)
        self.state, metrics = self.agent.update(self.state, batch)
        self.window["metrics"].append(metrics)
        self.window["key_batch"].append(float(from_key.mean()))

    # -- logging ---------------------------------------------------------------------------------
    def log_train(self, t: int) -> None:
        w, now = self.window, time.perf_counter()
        steps = t - w["t_start"]
        row: dict[str, Any] = {"step": t, "episodes": self.episodes,
                               "steps_per_sec": steps / max(now - w["t0"], 1e-9)}
        if w["returns"]:
            row["episode_return"] = float(np.mean(w["returns"]))
        if w["metrics"]:
            stacked = jax.device_get(jax.tree.map(lambda *xs: jnp.stack(xs), *w["metrics"]))
            row.update({k: float(np.nanmean(v)) for k, v in stacked.items()})
        if isinstance(self.explorer, AN2N):
            sims = np.asarray([s for s in w["sims"] if np.isfinite(s)])
            row.update(key_fraction_generated=w["key_gen"] / max(steps, 1),
                       dilemma_size=len(self.explorer.memory))
            if sims.size:
                row.update(sim_mean=float(sims.mean()), sim_max=float(sims.max()))
        if isinstance(self.replay, DualReplay):
            row.update(key_buffer_size=len(self.replay.key), non_key_buffer_size=len(self.replay.non))
            if w["key_batch"]:
                row["key_fraction_batch"] = float(np.mean(w["key_batch"]))
        self.train_log.row(row)
        if self.tb is not None:
            for k, v in row.items():
                if k != "step" and isinstance(v, float | int):
                    self.tb.add_scalar(f"train/{k}", v, t)
        self.window.update(metrics=[], key_batch=[], key_gen=0, sims=[], returns=[], t0=now,
                           t_start=t)

    def finish(self) -> None:
        lo, hi = action_bounds(self.env)
        save_policy(self.run_dir / FILENAME, self.agent.actor_params(self.state),
                    algo=self.cfg.algo, act_dim=self.act_dim, action_low=lo, action_high=hi)
        self.close()
        results.mark_done(self.run_dir)

    def close(self) -> None:
        self.eval_log.close()
        self.train_log.close()
        if self.tb is not None:
            self.tb.close()


def run(cfg: RunConfig) -> Path:
    """Train one run end to end; returns the run folder."""
    # The loop's numpy work is on tiny vectors: BLAS threads only spin and steal the core that
    # XLA computes on (docs/benchmarks.md, cost of ERM + AN2N).
    with threadpool_limits(limits=1, user_api="blas"):
        return _run(cfg)


def _run(cfg: RunConfig) -> Path:
    r = Run(cfg)
    T, warmup = cfg.total_steps, cfg.warmup_steps
    try:
        with Progress(T, enabled=cfg.progress) as bar:
            for t in range(T):
                if t % cfg.eval_every == 0:
                    r.evaluate(t)
                r.env_step(t)
                if t >= warmup and (t - warmup) % cfg.update_every == 0:
                    r.update(t)
                if (t + 1) % cfg.log_every == 0:
                    r.log_train(t + 1)
                bar.advance(t + 1, r.last_eval)
            r.evaluate(T, observe=False)
            bar.advance(T, r.last_eval)
    except BaseException:
        r.close()
        raise
    r.finish()
    return r.run_dir
