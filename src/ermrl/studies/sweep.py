"""Sweeps: which runs of a grid (grids.py) are still to run (`plan`: skip the finished, resume
the checkpointed, restart or redo the rest), and running them on the local pool or Ray
(executors.py, ray_backend.py). No JAX here: the runs execute in child processes.
"""

from __future__ import annotations

import dataclasses
import os
import signal
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from ermrl.core import results
from ermrl.core.config import RANDOM, RunConfig, to_dict
from ermrl.core.damage import damage
from ermrl.core.errors import ConfigError, RunDirError
from ermrl.core.folder import Folder
from ermrl.studies import analysis as analysis_
from ermrl.studies.grids import Grid, apply_settings, expand, load_grid


@dataclass
class Plan:
    todo: list[RunConfig]
    done: list[RunConfig]
    resume: list[RunConfig]  # unfinished with a checkpoint: continued from it
    restart: list[RunConfig]  # unfinished before its first checkpoint: run again from the start
    redo: list[RunConfig] = field(default_factory=list)  # damaged, emptied and run again


def plan(cfgs: list[RunConfig], redo_damaged: bool = False) -> Plan:
    """Sort runs into done (skipped), unfinished and new; refuse folders that hold something else
    and damaged runs (unless redo_damaged: they are then run again from the start)."""
    p = Plan([], [], [], [])
    for cfg in cfgs:
        d = cfg.run_dir()
        if not (d / results.CONFIG).is_file():
            results.check_run_dir(d, overwrite=False)  # refuses a non-empty non-run folder
            p.todo.append(cfg)
            continue
        if (why := damage(d)) is not None:
            if not redo_damaged:
                raise RunDirError(f"'{d}' is damaged ({why}); pass --redo-damaged to run it "
                                  "again from the start, or move it away")
            p.redo.append(cfg)
            p.todo.append(cfg)
            continue
        from ermrl.training import kinds  # JAX, once a finished run is there to compare

        stored = kinds.comparable(results.read_config(d)["config"])
        wanted = kinds.comparable(to_dict(cfg))
        if stored != wanted:
            diff = sorted(k for k in wanted if stored.get(k) != wanted[k])
            raise RunDirError(f"'{d}' holds a run with other settings ({', '.join(diff)}); "
                              "choose another --out or delete that folder")
        if results.is_done(d):
            p.done.append(cfg)
            continue
        (p.resume if (d / results.CHECKPOINT).is_file() else p.restart).append(cfg)
        p.todo.append(dataclasses.replace(cfg, overwrite=True))  # the worker resumes if it can
    return p


def write_manifest(out: Path, grid: Grid, cfgs: list[RunConfig]) -> None:
    """The runs the report expects, so that a missing run is shown as missing. A second grid
    run into the same folder adds its runs."""
    path = out / results.MANIFEST
    runs: dict[str, Any] = {}
    if path.is_file():
        runs = results.read_json(path).get("runs", {})
    runs.update({c.name: {"algo": c.algo, "variant": c.variant, "env": c.env, "seed": c.seed,
                          "total_steps": c.total_steps} for c in cfgs})
    Folder(out).write_json(results.MANIFEST, {"format": 1, "grid": dataclasses.asdict(grid),
                                              "runs": runs})


@dataclass(frozen=True)
class SweepArgs:
    """Run a grid of training runs (a preset or a TOML file); finished runs are skipped, so the
    same command continues an interrupted sweep."""

    preset: Literal["quick", "paper"] | None = None
    """'quick' (the pipeline in ~10 min on 2 cores) or 'paper' (the paper's 140 runs)."""
    file: Path | None = None
    """A grid file (TOML: algos, variants, envs, seeds, random, [overrides])."""
    out: Path | None = None
    """Folder of the sweep's run folders; default runs/<preset or file name>."""
    set: tuple[str, ...] = ()
    """Extra overrides KEY=VALUE for every run, e.g. --set total_steps=20000 an2n.gate=threshold;
    repeating the flag adds more."""
    workers: int = (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                    else os.cpu_count() or 1)
    """Runs at a time (local backend); each run is held to a core of its own (--pin-cores)."""
    pin_cores: bool = True
    """Local backend: hold worker k to core k mod (the cores this process may use, those other
    ermrl processes hold last)."""
    backend: Literal["local", "ray"] = "local"
    """'local': a pool of worker processes here; 'ray': one Ray task per run."""
    address: str | None = None
    """Ray cluster address (e.g. 'auto' or 'ray://host:10001'); unset starts a local Ray."""
    retries: int = 2
    """A run whose process dies or crashes is tried again this many times, from its checkpoint."""
    dry_run: bool = False
    """List the runs and what would happen to each (or that a sweep running in the folder has
    it now), and exit."""
    max_runs: int = 10_000
    """Refuse a grid of more runs than this before making any (a typo in seeds = [0, ...] can
    ask for millions)."""
    oversubscribe: bool = False
    """Local backend: allow more --workers than the cores this process may use (each run is
    slower, none faster)."""
    redo_damaged: bool = False
    """Run damaged run folders (unreadable config.json, garbled eval.csv, DONE without
    evaluations) again from the start instead of refusing the sweep."""


def run_sweep(args: SweepArgs) -> int:
    from ermrl.studies.executors import WORK

    if args.workers < 1:
        raise ConfigError(f"--workers must be a positive integer, got {args.workers}")
    if args.retries < 0:
        raise ConfigError(f"--retries must be >= 0, got {args.retries}")
    if args.max_runs < 1:
        raise ConfigError(f"--max-runs must be a positive integer, got {args.max_runs}")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    if args.backend == "local" and args.workers > (cores or 1) and not args.oversubscribe:
        raise ConfigError(f"--workers {args.workers} is more than the {cores} cores this process "
                          "may use; give at most that many, or pass --oversubscribe")
    grid = apply_settings(load_grid(args.preset, args.file), list(args.set))
    out = args.out or Path("runs") / (args.preset or Path(str(args.file)).stem)
    if out.exists() and not out.is_dir():
        raise RunDirError(f"--out '{out}' is a file; give a folder for the sweep")
    cfgs = expand(grid, out, args.max_runs)
    _refuse_links(out, cfgs)
    p = plan(cfgs, args.redo_damaged)
    analysis_.check(out, grid.analysis)
    _print_plan(out, cfgs, p, args)
    if args.dry_run:
        return 0
    # One sweep per folder: a second would start the same runs (each run's own lock would then
    # refuse them one by one, as failures). The OS drops the lock when the sweep dies.
    lock = results.RunLock(Folder(out).sub(WORK).make(), "swept").acquire()
    try:
        p = plan(cfgs, args.redo_damaged)  # planned again, now alone
        for cfg in p.redo:  # asked for: what the damaged folder held goes
            Folder(out).remove(cfg.run_dir().name)
        return _execute(args, out, grid, cfgs, p)
    finally:
        lock.release()


def _refuse_links(out: Path, cfgs: list[RunConfig]) -> None:
    """A link where the sweep writes (its files, _sweep/, a run's folder) is refused before
    anything is read or planned; each run's worker checks inside its own folder."""
    from ermrl.studies.executors import WORK

    folder = Folder(out)
    for name in (results.MANIFEST, analysis_.FILE, WORK, *(c.run_dir().name for c in cfgs)):
        folder.exists(name)
    if folder.exists(WORK):
        folder.sub(WORK).check_tree()


def _execute(args: SweepArgs, out: Path, grid: Grid, cfgs: list[RunConfig], p: Plan) -> int:
    from ermrl.core.progress import SweepProgress
    from ermrl.studies.executors import WORK, execute_local
    from ermrl.studies.ray_backend import execute_ray

    write_manifest(out, grid, cfgs)
    analysis_.write(out, grid.analysis)
    cost = {c.name: 0 if c.algo == RANDOM else c.total_steps for c in p.todo}
    bar = SweepProgress(len(p.todo), cost, lambda name: results.last_step(out / name))

    def done(o: Any) -> None:
        note = o.error if not o.ok else _final_note(out / o.name)
        bar.run_done(o.name, o.ok, o.seconds, note)

    def retry(o: Any) -> None:
        bar.note(f"retrying {o.name} (attempt {o.attempts + 1} of {args.retries + 1}): {o.error}")

    def tick(running: list[RunConfig]) -> None:
        bar.tick([c.name for c in running])

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt  # the executors then stop their workers, which checkpoint

    old_term = signal.signal(signal.SIGTERM, interrupt)
    try:
        if args.backend == "ray":
            outcomes = execute_ray(p.todo, out, args.workers, args.address, args.retries, done,
                                   retry, tick)
        else:
            workers = min(args.workers, max(1, len(p.todo)))  # never more than the runs
            outcomes = execute_local(p.todo, out, workers, args.retries, done, retry, tick,
                                     args.pin_cores)
    finally:
        signal.signal(signal.SIGTERM, old_term)
        bar.close()
    return _summary(out, outcomes, len(p.done), WORK)


def _print_plan(out: Path, cfgs: list[RunConfig], p: Plan, args: SweepArgs) -> None:
    new = len(p.todo) - len(p.resume) - len(p.restart) - len(p.redo)
    redo = f", {len(p.redo)} damaged to redo" if p.redo else ""
    print(f"sweep {out}: {len(cfgs)} runs, {len(p.done)} already done, {len(p.resume)} to resume, "
          f"{len(p.restart)} to restart{redo}, {new} new; backend {args.backend}")
    if args.dry_run:  # a look at a folder another sweep may be filling: say what it runs now
        from ermrl.studies.executors import WORK

        if sweeper := results.holder(out / WORK):
            print(f"  a sweep is running here ({sweeper}); this one would be refused until it ends")
        for c in cfgs:
            state = ("done" if c in p.done else "redo" if c in p.redo
                     else "running" if results.holder(c.run_dir())
                     else "resume" if c in p.resume else "restart" if c in p.restart else "new")
            print(f"  {state:<8} {c.name}")


def _summary(out: Path, outcomes: list[Any], skipped: int, work: str) -> int:
    failed = [o for o in outcomes if not o.ok]
    retried = [o for o in outcomes if o.attempts > 1]
    print(f"sweep {out}: {len(outcomes) - len(failed)} done, {skipped} skipped (already "
          f"done), {len(failed)} failed, {len(retried)} retried")
    for o in retried:
        print(f"  retried {o.name}: {o.attempts} attempts, {'done' if o.ok else 'failed'}")
    for o in failed:
        print(f"  failed {o.name}: {o.error}  (log: {o.log})")
    if failed:
        print(f"fix the cause and run the same command again: done runs are skipped "
              f"(logs in {out / work})")
    return 1 if failed else 0


def _final_note(run_dir: Path) -> str:
    try:
        row = results.read_csv(run_dir / results.EVAL)[-1]
        return f"final {float(row['mean_return']):.1f}"
    except (OSError, IndexError, KeyError, ValueError):
        return ""
