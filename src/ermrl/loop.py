"""The one interaction / update loop (spec section 6): `run(cfg) -> run_dir`. (Not train.py: a
submodule of that name would shadow the package-level function `ermrl.train` once imported.)"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import signal
import threading
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from threadpoolctl import threadpool_limits

from ermrl import checkpoint, results
from ermrl.algos import make_agent
from ermrl.config import RANDOM, RunConfig, to_dict, validate
from ermrl.envs import action_bounds, env_dims, make_env
from ermrl.errors import ConfigError, NonFiniteError, Stopped, WriteError
from ermrl.evaluate import episode_returns, evaluate
from ermrl.explore import make_explorer
from ermrl.logwindow import LogWindow
from ermrl.policy import FILENAME, save_policy
from ermrl.progress import Progress
from ermrl.replay import ReplaySettings, make_replay
from ermrl.threads import held_core
from ermrl.types import Explorer, Replay, Sample, Transition

log = logging.getLogger("ermrl")


def _tensorboard(cfg: RunConfig, run_dir: Path) -> Any:
    if not cfg.tensorboard:
        return None
    from tensorboardX import SummaryWriter

    return SummaryWriter(str(run_dir / "tb"))


class Run:
    """Everything one run holds: envs, agent state, replay, exploration, logs.

    `resume=True` continues the run in cfg.run_dir() from its checkpoint (checkpoint.py). A
    `replay` or `explorer` given replaces the one cfg names (a test's recording wrapper, a
    user's own component: anything with the types.Replay / types.Explorer methods)."""

    def __init__(self, cfg: RunConfig, resume: bool = False, *, replay: Replay | None = None,
                 explorer: Explorer | None = None) -> None:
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
        obs_dim, self.act_dim = env_dims(self.env)
        saved = checkpoint.load_for(self.run_dir, cfg, obs_dim, self.act_dim) if resume else None
        # Every check has passed: only now is the folder locked and written.
        if saved is None:
            self.lock = results.create_run_dir(self.run_dir, cfg.overwrite)
        else:
            self.lock = results.RunLock(self.run_dir).acquire()
        try:
            self._build(obs_dim, saved, replay, explorer)
        except BaseException:
            self.lock.release()
            raise

    def _build(self, obs_dim: int, saved: Any, replay: Replay | None,
               explorer: Explorer | None) -> None:
        cfg = self.cfg
        self.agent = make_agent(cfg, obs_dim, self.act_dim)
        # `is None`, not `or`: an empty replay is falsy
        self.replay: Replay = make_replay(cfg.replay, obs_dim, self.act_dim,
                                          ReplaySettings.of(cfg)) if replay is None else replay
        self.explorer: Explorer = explorer if explorer is not None else make_explorer(
            cfg.explore, cfg.an2n, cfg.erm, cfg.expl_noise, obs_dim, self.agent.stochastic,
            cfg.gamma)
        self.rng = np.random.default_rng(cfg.seed)
        self.state = self.agent.init(jax.random.PRNGKey(cfg.seed))
        self.obs, _ = self.env.reset(seed=cfg.seed)
        self.eval_env.reset(seed=cfg.seed + 100)
        self.env_rng: dict | None = None  # the train env's RNG just before its latest reset
        self.window = LogWindow()
        self.episodes, self.ep_return, self.last_eval = 0, 0.0, float("nan")
        self.to_record = sorted(cfg.record_states)
        self.t, self.at_boundary, self.stop_signal = 0, True, 0
        self.next_behaviour: Any = None  # behaviour(state, obs), when the latest update made it
        self.pending_updates = 0  # ERE episodic: updates owed by the current episode (0 at a
        # checkpoint, which is always taken at an episode boundary, after the phase)
        offsets: dict[str, int] | dict[str, None] = {"eval": None, "train": None}
        if saved is None:
            results.write_config(self.run_dir, to_dict(cfg), cfg.name, cfg.variant, obs_dim,
                                 self.act_dim)
        else:
            offsets = self.resume_from(checkpoint.load(*saved, self.state))
            results.record_resume(self.run_dir, self.t)
        self.eval_log = results.CsvLog(self.run_dir / results.EVAL,
                                       results.eval_columns(cfg.eval_episodes), offsets["eval"])
        self.train_log = results.CsvLog(self.run_dir / results.TRAIN, self._train_columns(),
                                        offsets["train"])
        self.tb = _tensorboard(cfg, self.run_dir)
        every = cfg.checkpoint_every
        self.next_checkpoint = (self.t // every + 1) * every if every else None

    def _train_columns(self) -> list[str]:
        cols = ["step", "episodes", "episode_return", "steps_per_sec", *self.agent.metric_names]
        if self.cfg.updates_per_step > 1:  # only then: files of N = 1 runs stay as they were
            cols.append("updates")
        return [*cols, *self.explorer.train_columns, *self.replay.train_columns]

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
            results.record_states(self.run_dir, t, states, q, episodes)
        if observe:
            def value(s: np.ndarray) -> np.ndarray:
                return np.asarray(agent.q(state, s, agent.act(state, s)))

            def q(s: np.ndarray, a: np.ndarray) -> np.ndarray:
                return np.asarray(agent.q(state, s, a))

            self.explorer.observe_evaluation(episodes, value, q)

    # -- one environment step and one update, as the phases step_profile.py times --------------
    def behaviour(self) -> tuple[np.ndarray, np.ndarray]:
        """(loc, scale) for the current observation. The latest update computed it under its new
        parameters (Agent.train_step). A float32 numpy array goes to the jitted call as is
        (jnp.asarray would first run a dtype conversion as its own dispatched op), and np.asarray
        reads each result in ~1 us where jax.device_get takes ~25 (docs/performance.md)."""
        behaviour, self.next_behaviour = self.next_behaviour, None
        if behaviour is None:  # no update since the last action (warm-up ended, update_every)
            behaviour = self.agent.behaviour(self.state, np.asarray(self.obs, np.float32))
        loc, scale = (np.asarray(x) for x in behaviour)
        return loc, scale

    def explore(self, t: int, loc: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, bool]:
        action, key = self.explorer(self.obs, loc, scale, self.rng, t / self.cfg.total_steps)
        if not np.all(np.isfinite(action)):
            self.fail(f"non-finite action {np.asarray(action).tolist()} at step {t}")
        return action, key

    def act(self, t: int) -> tuple[np.ndarray, bool]:
        if t < self.cfg.warmup_steps:  # uniform random warm-up, never key (spec A12)
            return self.rng.uniform(-1.0, 1.0, self.act_dim), False
        return self.explore(t, *self.behaviour())

    def transition(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool]:
        next_obs, reward, terminated, truncated, _ = self.env.step(action.astype(np.float32))
        return next_obs, float(reward), bool(terminated), bool(truncated)

    def store(self, action: np.ndarray, reward: float, next_obs: np.ndarray, terminated: bool,
              key: bool) -> None:
        # Truncation stores the real final observation and terminated = 0, so it bootstraps.
        self.replay.add(Transition(self.obs, action, reward, next_obs, terminated, key))

    def advance(self, reward: float, next_obs: np.ndarray, episode_end: bool) -> None:
        self.ep_return += reward
        self.obs = next_obs
        self.at_boundary = episode_end
        if episode_end:
            self.window.returns.append(self.ep_return)
            self.episodes, self.ep_return = self.episodes + 1, 0.0
            self.env_rng = checkpoint.rng_state(self.env.unwrapped.np_random)
            self.obs, _ = self.env.reset()

    def env_step(self, t: int) -> None:
        action, key = self.act(t)
        next_obs, reward, terminated, truncated = self.transition(action)
        self.store(action, reward, next_obs, terminated, key)
        self.advance(reward, next_obs, terminated or truncated)

    def step(self, t: int) -> None:
        """One environment step and the updates it is owed."""
        cfg = self.cfg
        self.env_step(t)
        if t >= cfg.warmup_steps and (t - cfg.warmup_steps) % cfg.update_every == 0:
            if cfg.updates_per_episode:
                self.pending_updates += cfg.updates_per_step
            else:
                for _ in range(cfg.updates_per_step):
                    self.update(t)
        if self.pending_updates and (self.at_boundary or t == cfg.total_steps - 1):
            self.update_episode(t, self.pending_updates)
            self.pending_updates = 0

    def draw(self, t: int) -> Sample:
        return self.replay.sample(self.cfg.batch_size, self.rng, t / self.cfg.total_steps)

    def learn(self, t: int, sample: Sample) -> None:
        # train_step donates the old state's buffers to the new one: nothing may keep the old.
        self.state, metrics, self.next_behaviour = self.agent.train_step(
            self.state, sample.batch, np.asarray(self.obs, np.float32))
        td = metrics.pop("td_abs")
        if self.replay.prioritised:  # the one host round trip a prioritised replay costs
            self.replay.update_priorities(sample.index, np.asarray(td))
        self.window.metrics.append(metrics)
        self.window.update_steps.append(t)

    def update(self, t: int) -> None:
        self.learn(t, self.draw(t))

    def update_episode(self, t: int, n: int) -> None:
        """ERE's paper mode: the n updates of the episode that just ended, as one phase."""
        self.replay.start_phase(n)
        for _ in range(n):
            self.update(t)

    # -- logging ---------------------------------------------------------------------------------
    def log_train(self, t: int) -> None:
        stacked = self.check_finite()
        row = self.window.row(t, self.episodes, stacked, self.explorer, self.replay,
                              updates=self.cfg.updates_per_step > 1)
        self.window = LogWindow(t_start=t)
        self.train_log.row(row)
        if self.tb is not None:
            for k, v in row.items():
                if k != "step" and isinstance(v, float | int):
                    self.tb.add_scalar(f"train/{k}", v, t)

    # -- guards and checkpoints ------------------------------------------------------------------
    def fail(self, what: str) -> None:
        raise NonFiniteError(f"{what}; {checkpoint.what_next(self.run_dir, 'fix the cause')}")

    def check_finite(self) -> dict[str, np.ndarray]:
        """Losses of the current window (naming the first bad step) and every parameter; returns
        the window's losses stacked, for the train.csv row."""
        w, stacked = self.window, self.window.stacked()
        if stacked:
            for k, v in stacked.items():
                skipped = k in self.agent.skipped_metrics  # NaN where the update skipped it
                bad = np.flatnonzero(np.isinf(v) if skipped else ~np.isfinite(v))
                if bad.size:
                    self.fail(f"non-finite {k} ({v[bad[0]]}) at step {w.update_steps[bad[0]]}")
        if not bool(_all_finite(self.state)):
            leaves = jax.tree_util.tree_flatten_with_path(jax.device_get(self.state))[0]
            name = next(jax.tree_util.keystr(p) for p, x in leaves
                        if np.issubdtype(x.dtype, np.floating) and not np.isfinite(x).all())
            self.fail(f"non-finite parameter {name} at step {self.t}")
        return stacked

    def snapshot(self, t: int) -> checkpoint.Snapshot:
        return checkpoint.Snapshot(
            step=t, agent=self.state, replay=self.replay.state(), explorer=self.explorer.state(),
            obs=np.asarray(self.obs), rng=checkpoint.rng_state(self.rng), env_rng=self.env_rng,
            eval_env_rng=checkpoint.rng_state(self.eval_env.unwrapped.np_random),
            episodes=self.episodes, last_eval=self.last_eval, to_record=self.to_record,
            window=self.window, logs={"eval": self.eval_log.tell(), "train": self.train_log.tell()})

    def resume_from(self, snap: checkpoint.Snapshot) -> dict[str, int]:
        """Put this freshly built run into a checkpoint's state; returns the logs' offsets."""
        self.state = snap.agent
        self.replay.restore(snap.replay)
        self.explorer.restore(snap.explorer)
        self.rng = checkpoint.make_rng(snap.rng)
        self.env_rng = snap.env_rng
        if self.env_rng is not None:  # replay the reset that began the current episode
            self.env.unwrapped.np_random = checkpoint.make_rng(self.env_rng)
            self.obs, _ = self.env.reset()
        if not np.array_equal(np.asarray(self.obs), snap.obs):
            log.warning("the env did not reproduce its state from its RNG: the resumed run goes "
                        "on correctly but will not match an uninterrupted one digit for digit")
        self.eval_env.unwrapped.np_random = checkpoint.make_rng(snap.eval_env_rng)
        self.episodes, self.last_eval, self.to_record = snap.episodes, snap.last_eval, snap.to_record
        self.window = snap.window
        self.t, self.at_boundary = snap.step, True  # checkpoints are taken at episode boundaries
        return snap.logs

    def checkpoint(self, t: int) -> None:
        self.check_finite()  # a checkpoint is always a good one
        checkpoint.save(self.run_dir, self.cfg, (int(self.obs.shape[0]), self.act_dim),
                        self.snapshot(t))
        every = self.cfg.checkpoint_every
        self.next_checkpoint = (t // every + 1) * every if every else None

    def finish(self) -> None:
        self.check_finite()
        lo, hi = action_bounds(self.env)
        save_policy(self.run_dir / FILENAME, self.agent.actor_params(self.state),
                    algo=self.cfg.algo, act_dim=self.act_dim, action_low=lo, action_high=hi)
        self.eval_log.close()
        self.train_log.close()
        results.mark_done(self.run_dir)
        if not self.cfg.keep_checkpoint:
            (self.run_dir / checkpoint.FILENAME).unlink(missing_ok=True)
        self.close()

    def close(self) -> None:
        self.eval_log.close()
        self.train_log.close()
        if self.tb is not None:
            self.tb.close()
        self.lock.release()


@jax.jit
def _all_finite(tree: Any) -> jax.Array:
    leaves = [x for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating)]
    return jnp.all(jnp.stack([jnp.isfinite(x).all() for x in leaves]))


def run(cfg: RunConfig, resume: bool = False, **parts: Any) -> Path:
    """Train one run end to end (or continue it from its checkpoint); returns the run folder.
    `parts`: Run's `replay=` / `explorer=`, in place of the ones cfg names."""
    if cfg.algo == RANDOM:  # the paper's Random row: evaluation only, no learner
        from ermrl.random_policy import run_random

        return run_random(cfg)
    validate(cfg)
    # Affinity before JAX's backend starts its threads, which inherit it. The loop's numpy work
    # is on tiny vectors: BLAS threads only spin and steal the core that XLA computes on
    # (docs/benchmarks.md, cost of ERM + AN2N).
    with held_core(cfg.cpu), threadpool_limits(limits=1, user_api="blas"):
        return _run(Run(cfg, resume, **parts))


def resume(run_dir: Path, cpu: int | str | None = None) -> Path:
    """Continue a stopped or killed run from its last checkpoint (`ermrl resume`), optionally
    held to another core than it had."""
    cfg = checkpoint.config_of(Path(run_dir))
    return run(dataclasses.replace(cfg, cpu=cpu) if cpu is not None else cfg, resume=True)


class _StopOnSignal:
    """SIGINT/SIGTERM ask the run to checkpoint at the next episode boundary and stop; a second
    signal stops it at once (the default handlers are back)."""

    def __init__(self, r: Run) -> None:
        self.r = r
        self.old: dict[int, Any] = {}

    def __enter__(self) -> None:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.old[sig] = signal.signal(sig, self.handle)

    def handle(self, signum: int, frame: Any) -> None:
        self.r.stop_signal = signum
        for sig, h in self.old.items():
            signal.signal(sig, h)

    def __exit__(self, *exc: object) -> None:
        for sig, h in self.old.items():
            signal.signal(sig, h)


def _run(r: Run) -> Path:
    cfg = r.cfg
    T = cfg.total_steps
    try:
        with _StopOnSignal(r), Progress(T, enabled=cfg.progress) as bar:
            for t in range(r.t, T):
                r.t = t
                if r.at_boundary and (r.stop_signal or (r.next_checkpoint or T) <= t):
                    r.checkpoint(t)
                    if r.stop_signal:
                        name = signal.Signals(r.stop_signal).name
                        raise Stopped(f"stopped by {name} at step {t}; checkpoint written: "
                                      f"continue with 'ermrl resume {r.run_dir}'", r.stop_signal)
                if t % cfg.eval_every == 0:
                    r.evaluate(t)
                r.step(t)
                if (t + 1) % cfg.log_every == 0:
                    r.log_train(t + 1)
                bar.advance(t + 1, r.last_eval)
            r.t = T
            r.evaluate(T, observe=False)
            bar.advance(T, r.last_eval)
        r.finish()
    except OSError as e:
        with contextlib.suppress(OSError):  # closing may fail the same way
            r.close()
        raise WriteError.of(e, checkpoint.what_next(r.run_dir, "free space")) from None
    except BaseException:
        r.close()
        raise
    return r.run_dir
