"""One run's session around the step engine (engine.py): `run(cfg) -> run_dir`, `resume(dir)`.

The session owns the run folder: the lock, config.json, eval.csv and train.csv, checkpoints, the
signals that stop a run at its next episode boundary, and the finish. (Not train.py: a submodule
of that name would shadow the package-level function `ermrl.train` once imported.)"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import signal
import threading
import time
from pathlib import Path
from typing import Any, Literal

import numpy as np
from threadpoolctl import threadpool_limits

from ermrl.core import results
from ermrl.core.config import RANDOM, RunConfig, to_dict
from ermrl.core.errors import ConfigError, Stopped, WriteError
from ermrl.core.folder import Folder
from ermrl.core.progress import Progress
from ermrl.core.threads import held_core
from ermrl.core.types import Explorer, Replay
from ermrl.training import checkpoint, kinds, memory, plugins, tracking
from ermrl.training.engine import Engine
from ermrl.training.envs import action_bounds, env_dims, make_env
from ermrl.training.evaluate import episode_returns
from ermrl.training.logwindow import LogWindow
from ermrl.training.policy import FILENAME, save_policy

log = logging.getLogger("ermrl")


class Run:
    """One run's session: its folder, lock, logs, checkpoints and finish, around the step engine
    (engine.py) that holds the envs, the learner, the replay and the explorer.

    `resume=True` continues the run in cfg.run_dir() from its checkpoint (checkpoint.py). A
    `replay` or `explorer` given replaces the one cfg names (engine.Engine). cfg has passed
    `checks.validate` (`run` checks it, once, before it holds a core)."""

    def __init__(self, cfg: RunConfig, resume: bool = False, *, replay: Replay | None = None,
                 explorer: Explorer | None = None) -> None:
        if cfg.tensorboard:
            try:
                import tensorboardX  # noqa: F401
            except ImportError:
                raise ConfigError("--tensorboard needs the tensorboard extra: "
                                  "pip install 'ermrl[tensorboard]'") from None
        self.cfg, self.run_dir = cfg, cfg.run_dir()
        if resume:
            results.check_writable(self.run_dir)
            tracking.check(self.run_dir)
        env, eval_env = make_env(cfg.env, cfg.max_episode_steps), make_env(cfg.env,
                                                                           cfg.max_episode_steps)
        obs_dim, act_dim = env_dims(env)
        saved = checkpoint.load_for(self.run_dir, cfg, obs_dim, act_dim) if resume else None
        memory.check(cfg, obs_dim, act_dim, resume=saved is not None)
        try:
            self.engine = Engine(cfg, env, eval_env, obs_dim, act_dim, replay, explorer,
                                 lambda: checkpoint.what_next(self.run_dir, "fix the cause"))
        except MemoryError as e:
            raise memory.refuse_memory_error(e) from None
        # Every check has passed: only now is the folder locked and written.
        if saved is None:
            self.lock = results.create_run_dir(self.run_dir, cfg.overwrite)
        else:
            self.lock = results.RunLock(self.run_dir).acquire()
        try:
            self._open(saved, obs_dim, act_dim)
        except BaseException:
            self.lock.release()
            raise

    def _open(self, saved: Any, obs_dim: int, act_dim: int) -> None:
        cfg, e = self.cfg, self.engine
        self.last_eval, self.to_record = float("nan"), sorted(cfg.record_states)
        self.stop_signal = 0
        offsets: dict[str, int] | dict[str, None] = {"eval": None, "train": None}
        if saved is None:
            results.write_config(self.run_dir, to_dict(cfg), cfg.name, cfg.variant, obs_dim,
                                 act_dim)
        else:
            arrays, meta = saved
            offsets = self.resume_from(checkpoint.load(arrays, meta, e.state))
            results.record_resume(self.run_dir, e.t)
        folder = Folder(self.run_dir)
        self.eval_log = results.CsvLog(folder, results.EVAL,
                                       results.eval_columns(cfg.eval_episodes), offsets["eval"])
        self.train_log = results.CsvLog(folder, results.TRAIN, self._train_columns(),
                                        offsets["train"])
        self.trackers = tracking.Trackers(cfg, self.run_dir)
        self.started = (time.monotonic(), e.t, len(results.read_config(self.run_dir)
                                                   .get("usage", [])))
        every = cfg.checkpoint_every
        self.next_checkpoint = (e.t // every + 1) * every if every else None

    def _train_columns(self) -> list[str]:
        e = self.engine
        cols = ["step", "episodes", "episode_return", "steps_per_sec", *e.agent.metric_names]
        if self.cfg.updates_per_step > 1:  # a column only where a step has several updates
            cols.append("updates")
        return [*cols, *e.explorer.train_columns, *e.replay.train_columns]

    def evaluate(self, t: int, observe: bool = True) -> None:
        e = self.engine
        episodes = e.evaluation()
        row = results.eval_row(t, episode_returns(episodes), [len(ep.rewards) for ep in episodes])
        self.last_eval = row["mean_return"]
        self.eval_log.row(row)
        self.trackers.log("eval", row, t)
        if self.to_record and self.to_record[0] <= t:
            self.to_record = [s for s in self.to_record if s > t]
            states = np.concatenate([ep.states for ep in episodes])
            q = np.asarray(e.agent.q(e.state, states, e.agent.act(e.state, states)))
            results.record_states(self.run_dir, t, states, q, episodes)
        if observe:
            e.observe(episodes)

    def log_train(self, t: int) -> None:
        e = self.engine
        stacked = e.check_finite()
        row = e.window.row(t, e.episodes, stacked, e.explorer, e.replay,
                           updates=self.cfg.updates_per_step > 1)
        e.window = LogWindow(t_start=t)
        self.train_log.row(row)
        self.trackers.log("train", row, t)

    # -- checkpoints -----------------------------------------------------------------------------
    def snapshot(self, t: int) -> checkpoint.Snapshot:
        return self.engine.snapshot(t, last_eval=self.last_eval, to_record=self.to_record,
                                    logs={"eval": self.eval_log.mark(),
                                          "train": self.train_log.mark()})

    def resume_from(self, snap: checkpoint.Snapshot) -> dict[str, int]:
        """Put this freshly built run into a checkpoint's state; returns the logs' offsets."""
        self.engine.restore(snap)
        self.last_eval, self.to_record = snap.last_eval, snap.to_record
        return {k: v["bytes"] for k, v in snap.logs.items()}

    def checkpoint(self, t: int) -> None:
        e = self.engine
        e.check_finite()  # a checkpoint is always a good one
        checkpoint.save(self.run_dir, self.cfg, (int(e.obs.shape[0]), e.act_dim), self.snapshot(t))
        self.usage(t)
        every = self.cfg.checkpoint_every
        self.next_checkpoint = (t // every + 1) * every if every else None

    def usage(self, t: int) -> None:
        """This session's steps, wall time and peak memory, into config.json."""
        t0, step0, segment = self.started
        results.record_usage(self.run_dir, segment, step0, t, time.monotonic() - t0)

    def finish(self) -> None:
        e = self.engine
        e.check_finite()
        lo, hi = action_bounds(e.env)
        save_policy(self.run_dir / FILENAME, e.agent.actor_params(e.state),
                    algo=self.cfg.algo, act_dim=e.act_dim, action_low=lo, action_high=hi)
        self.usage(self.engine.t)
        self.close(done=True)

    def close(self, done: bool = False) -> None:
        """The logs, then (a finished run) DONE and the checkpoint's removal, then the
        trackers (TensorBoard, W&B) and the lock: DONE is written while the folder is still locked, so
        no sweep sees the run unfinished and free."""
        self.eval_log.close()
        self.train_log.close()
        if done:
            results.mark_done(self.run_dir)
            if not self.cfg.keep_checkpoint:
                Folder(self.run_dir).remove(checkpoint.FILENAME)
        self.trackers.close()
        self.lock.release()


def run(cfg: RunConfig, resume: bool = False, **parts: Any) -> Path:
    """Train one run end to end (or continue it from its checkpoint); returns the run folder.
    `parts`: Run's `replay=` / `explorer=`, in place of the ones cfg names. Kinds it names from
    the user's package are imported (plugins.py), and their settings groups added at their
    defaults where cfg lacks them."""
    cfg = plugins.complete(cfg)
    kinds.validate(cfg)  # before held_core, which would take a bad --cpu as a failed write
    if cfg.algo == RANDOM:  # the paper's Random row: evaluation only, no learner
        from ermrl.training.random_policy import run_random

        return run_random(cfg)
    # Affinity before JAX's backend starts its threads, which inherit it. The loop's numpy work
    # is on tiny vectors: BLAS threads only spin and steal the core that XLA computes on
    # (docs/benchmarks.md, cost of ERM + AN2N).
    with held_core(cfg.cpu), threadpool_limits(limits=1, user_api="blas"):
        return _run(Run(cfg, resume, **parts))


def resume(run_dir: Path, cpu: int | Literal["auto"] | None = None,
           allow_import: tuple[str, ...] = ()) -> Path:
    """Continue a stopped or killed run from its last checkpoint (`ermrl resume`), optionally
    held to another core than it had. A 'module:Class' env, algorithm or replay in the folder's
    config.json is imported only if `allow_import` names its module: the folder may be
    anyone's."""
    results.check_writable(Path(run_dir))  # before the folder's files are believed
    # the folder's own fields first, then the imports
    cfg = checkpoint.config_of(Path(run_dir), allow_import)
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
    cfg, e = r.cfg, r.engine
    T = cfg.total_steps
    try:
        with _StopOnSignal(r), Progress(T, enabled=cfg.progress) as bar:
            for t in range(e.t, T):
                e.t = t
                if e.at_boundary and (r.stop_signal or (r.next_checkpoint or T) <= t):
                    r.checkpoint(t)
                    if r.stop_signal:
                        name = signal.Signals(r.stop_signal).name
                        raise Stopped(f"stopped by {name} at step {t}; checkpoint written: "
                                      f"continue with 'ermrl resume {r.run_dir}'", r.stop_signal)
                if t % cfg.eval_every == 0:
                    r.evaluate(t)
                e.step(t)
                if (t + 1) % cfg.log_every == 0:
                    r.log_train(t + 1)
                bar.advance(t + 1, r.last_eval)
            e.t = T
            r.evaluate(T, observe=False)
            bar.advance(T, r.last_eval)
        r.finish()
    except OSError as err:
        with contextlib.suppress(OSError):  # closing may fail the same way
            r.close()
        raise WriteError.of(err, checkpoint.what_next(r.run_dir, "free space")) from None
    except BaseException:
        r.close()
        raise
    return r.run_dir
