"""The one interaction / update loop (spec section 6): `run(cfg) -> run_dir`.

(Named loop.py, not train.py, so that the package-level function `ermrl.train` is not shadowed by
a submodule of the same name once imported.)
"""

from __future__ import annotations

import io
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
from ermrl.policy import FILENAME, save_policy, write_bytes_atomic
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
        results.write_config(self.run_dir, to_dict(cfg), cfg.name, cfg.variant, obs_dim,
                             self.act_dim)
        self.eval_log = results.CsvLog(self.run_dir / results.EVAL,
                                       results.eval_columns(cfg.eval_episodes))
        self.train_log = results.CsvLog(self.run_dir / results.TRAIN, self._train_columns())
        self.tb = _tensorboard(cfg, self.run_dir)
        self.window: dict[str, Any] = {"metrics": [], "key_batch": [], "key_gen": 0, "sims": [],
                                       "returns": [], "t0": time.perf_counter(), "t_start": 0}
        self.episodes, self.ep_return, self.last_eval = 0, 0.0, float("nan")
        self.to_record = sorted(cfg.record_states)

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
        row = results.eval_row(t, episode_returns(episodes), [len(ep.rewards) for ep in episodes])
        self.last_eval = row["mean_return"]
        self.eval_log.row(row)
        if self.tb is not None:
            self.tb.add_scalar("eval/mean_return", row["mean_return"], t)
        if self.to_record and self.to_record[0] <= t:
            self.to_record = [s for s in self.to_record if s > t]
            states = np.concatenate([ep.states for ep in episodes])
            q = np.asarray(agent.q(state, states, agent.act(state, states)))
            record_states(self.run_dir, t, states, q, episodes)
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


def record_states(run_dir: Path, t: int, states: np.ndarray, q: np.ndarray,
                  episodes: list) -> None:
    """states/step_<t>.npz: the evaluation states, Q(s, pi(s)) and each state's episode index."""
    ep_index = np.concatenate([np.full(len(ep.rewards), i) for i, ep in enumerate(episodes)])
    buf = io.BytesIO()
    np.savez(buf, step=np.int64(t), states=states, q=q.astype(np.float32), episode=ep_index)
    (run_dir / results.STATES).mkdir(exist_ok=True)
    write_bytes_atomic(run_dir / results.STATES / f"step_{t}.npz", buf.getvalue())


def run_random(cfg: RunConfig) -> Path:
    """The paper's Random row: the uniform random policy, evaluated on the usual schedule.

    Nothing learns, so no training steps are taken between evaluations."""
    validate(cfg)
    env = make_env(cfg.env, cfg.max_episode_steps)
    run_dir = cfg.run_dir()
    results.create_run_dir(run_dir, cfg.overwrite)
    obs_dim, act_dim = env_dims(env)
    results.write_config(run_dir, to_dict(cfg), cfg.name, cfg.variant, obs_dim, act_dim)
    rng = np.random.default_rng(cfg.seed)
    env.reset(seed=cfg.seed + 100)
    log = results.CsvLog(run_dir / results.EVAL, results.eval_columns(cfg.eval_episodes))
    with log:
        for t in [*range(0, cfg.total_steps, cfg.eval_every), cfg.total_steps]:
            eps = evaluate(env, lambda o: rng.uniform(-1.0, 1.0, act_dim), cfg.eval_episodes)
            log.row(results.eval_row(t, episode_returns(eps), [len(e.rewards) for e in eps]))
    results.mark_done(run_dir)
    return run_dir


def run(cfg: RunConfig) -> Path:
    """Train one run end to end; returns the run folder."""
    if cfg.algo == "random":
        return run_random(cfg)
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
