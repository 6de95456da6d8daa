"""Grids of runs: a preset or TOML file -> one RunConfig per (env, seed, algorithm, variant).

A grid file names `algos`, `variants`, `envs`, `seeds`, `random` (add the random-policy row), its
declared `[analysis]` (analysis.py: the metric and comparisons the report's verdicts use) and
an `[overrides]` table of RunConfig fields (nested tables for td3, sac, erm and an2n). `variants`
is a list of built-in names (config.VARIANTS) or a table of tables: `[variants.erm]` runs a
built-in (its table may pin settings, not change its replay or exploration); `[variants.NAME]`
with `replay`, `explore` and any overrides defines a custom variant, whose name the run folders,
config.json and the report's rows carry. Each run gets its own folder `<out>/<run name>`; `plan`
decides which of them are still to run. No JAX here: the runs execute in child processes
(executors.py).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import signal
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from ermrl import analysis as analysis_
from ermrl import results
from ermrl.analysis import Analysis
from ermrl.config import LEARNERS, RANDOM, VARIANTS, RunConfig, from_dict, to_dict, validate
from ermrl.errors import ConfigError, RunDirError
from ermrl.grids import IDENTITY, NO_CPU, check_shapes, custom_variants

PRESETS = ("quick", "paper")


@dataclass(frozen=True)
class Grid:
    algos: tuple[str, ...]
    variants: tuple[str, ...]
    envs: tuple[str, ...]
    seeds: tuple[int, ...]
    random: bool = True
    overrides: dict[str, Any] = field(default_factory=dict)
    custom: dict[str, dict[str, Any]] = field(default_factory=dict)  # name -> replay, explore, ...
    analysis: Analysis = field(default_factory=Analysis)  # [analysis] (analysis.py)


def load_grid(preset: str | None, file: Path | None) -> Grid:
    if (preset is None) == (file is None):
        raise ConfigError("give exactly one of --preset {quick,paper} or --file GRID.toml")
    if preset is not None:
        if preset not in PRESETS:
            raise ConfigError(f"--preset must be one of {', '.join(PRESETS)}, got '{preset}'")
        text = resources.files("ermrl.presets").joinpath(f"{preset}.toml").read_text()
        where = f"preset '{preset}'"
    else:
        assert file is not None
        if not file.is_file():
            raise ConfigError(f"--file '{file}' does not exist")
        text, where = file.read_text(), f"'{file}'"
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{where} is not valid TOML: {e}") from None
    return parse_grid(raw, where)


def parse_grid(raw: dict[str, Any], where: str = "grid") -> Grid:
    known = {f.name for f in dataclasses.fields(Grid)} - {"custom"}  # "analysis": a table
    if unknown := sorted(set(raw) - known):
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; "
                          f"a grid has {', '.join(sorted(known))}")
    check_shapes(raw, where)
    variants = raw.get("variants", ("base",))
    custom = custom_variants(variants, where) if isinstance(variants, dict) else {}
    try:
        grid = Grid(algos=tuple(raw.get("algos", ())), variants=tuple(variants),
                    envs=tuple(raw.get("envs", ())), seeds=tuple(raw.get("seeds", (0,))),
                    random=bool(raw.get("random", False)), overrides=dict(raw.get("overrides", {})),
                    custom=custom)
        if "analysis" in raw:
            grid = dataclasses.replace(grid, analysis=analysis_.parse(raw["analysis"], where,
                                                                      grid.variants))
    except (TypeError, ValueError) as e:
        raise ConfigError(f"{where}: {e}") from None
    if not grid.envs or not (grid.algos or grid.random):
        raise ConfigError(f"{where}: needs at least one env and one algorithm (or random = true)")
    if bad := [v for v in grid.variants if v not in VARIANTS and v not in custom]:
        raise ConfigError(f"{where}: unknown variant(s) {', '.join(map(str, bad))}; choose from "
                          f"{', '.join(VARIANTS)} or define one as a [variants.NAME] table")
    if bad := [a for a in grid.algos if a not in LEARNERS]:
        raise ConfigError(f"{where}: unknown algorithm(s) {', '.join(bad)}; choose from "
                          f"{', '.join(LEARNERS)} (and random = true for the random row)")
    if not all(isinstance(s, int) and not isinstance(s, bool) for s in grid.seeds):
        raise ConfigError(f"{where}: seeds must be integers, got {list(grid.seeds)}")
    return grid


def apply_settings(grid: Grid, settings: list[str]) -> Grid:
    """`--set total_steps=20000 --set an2n.gate=threshold`: values are read as TOML values
    (a bare word is a string)."""
    overrides = _deep_copy(grid.overrides)
    for item in settings:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set needs KEY=VALUE, got '{item}'")
        try:
            parsed = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            parsed = value
        *heads, last = key.strip().replace("-", "_").split(".")
        node = overrides
        for h in heads:
            node = node.setdefault(h, {})
        node[last] = parsed
    return dataclasses.replace(grid, overrides=overrides)


def _deep_copy(d: dict[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, dict) else v for k, v in d.items()}


def _merge(base: dict[str, Any], over: dict[str, Any], where: str, path: str = "") -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        if k not in base:
            raise ConfigError(f"{where}: unknown setting '{path}{k}'")
        if isinstance(base[k], dict):
            if not isinstance(v, dict):
                raise ConfigError(f"{where}: '{path}{k}' is a group of settings; set its fields "
                                  f"({path}{k}.NAME = ...), not '{path}{k}' itself")
            out[k] = _merge(base[k], v, where, f"{path}{k}.")
        else:
            out[k] = v
    return out


def expand(grid: Grid, out: Path) -> list[RunConfig]:
    """One config per run, seed-major (every variant of seed 0 first), random runs first."""
    if forbidden := sorted({*IDENTITY, "replay", "explore"} & set(grid.overrides)):
        raise ConfigError(f"the grid's overrides may not set {', '.join(forbidden)}: "
                          "use algos, envs, seeds and variants")
    if "cpu" in grid.overrides:
        raise ConfigError(f"the grid's overrides (or --set) {NO_CPU}")
    base = _merge(to_dict(RunConfig()), grid.overrides, "the grid's [overrides]")
    per_variant = {RANDOM: (base, "the grid's [overrides]")}
    for v in grid.variants:
        if v in grid.custom and v not in VARIANTS:
            at = f"[variants.{v}]"
            per_variant[v] = (_merge(base, {**grid.custom[v], "variant_name": v}, at), at)
        elif v in grid.custom:
            at = f"[variants.{v}]"
            per_variant[v] = (_merge({**base, "replay": VARIANTS[v][0], "explore": VARIANTS[v][1]},
                                     grid.custom[v], at), at)
        else:
            per_variant[v] = ({**base, "replay": VARIANTS[v][0], "explore": VARIANTS[v][1]},
                              "the grid's [overrides]")
    cells: list[tuple[str, dict[str, Any]]] = []
    if grid.random:
        cells += [(RANDOM, dict(algo=RANDOM, env=e, seed=s)) for s in grid.seeds
                  for e in grid.envs]
    cells += [(v, dict(algo=a, env=e, seed=s)) for s in grid.seeds for e in grid.envs
              for a in grid.algos for v in grid.variants]
    cfgs = []
    for v, cell in cells:
        settings, at = per_variant[v]
        try:
            cfg = from_dict({**settings, **cell, "progress": False})
            cfg = dataclasses.replace(cfg, out=out / cfg.name)
            validate(cfg)
        except (TypeError, ValueError, ConfigError) as e:
            raise ConfigError(f"{at} does not make a valid config: {e}") from None
        cfgs.append(cfg)
    _check_envs({c.env for c in cfgs})
    return cfgs


def _check_envs(envs: set[str]) -> None:
    """Unknown gymnasium ids fail here, before any run starts (module:... ids are checked by
    the run itself)."""
    import gymnasium as gym

    for env in sorted(envs):
        if ":" in env:
            continue
        try:
            gym.spec(env)
        except gym.error.Error as e:
            raise ConfigError(f"unknown env '{env}' in the grid ({e})") from None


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
        if (why := results.damage(d)) is not None:
            if not redo_damaged:
                raise RunDirError(f"'{d}' is damaged ({why}); pass --redo-damaged to run it "
                                  "again from the start, or move it away")
            p.redo.append(cfg)
            p.todo.append(cfg)
            continue
        stored = results.comparable(results.read_config(d)["config"])
        wanted = results.comparable(to_dict(cfg))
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
    out.mkdir(parents=True, exist_ok=True)
    results.write_json_atomic(path, {"format": 1, "grid": dataclasses.asdict(grid), "runs": runs})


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
    """Extra overrides KEY=VALUE for every run, e.g. --set total_steps=20000 an2n.gate=threshold."""
    workers: int = os.cpu_count() or 1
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
    redo_damaged: bool = False
    """Run damaged run folders (unreadable config.json, garbled eval.csv, DONE without
    evaluations) again from the start instead of refusing the sweep."""


def run_sweep(args: SweepArgs) -> int:
    from ermrl.executors import WORK

    if args.workers < 1:
        raise ConfigError(f"--workers must be a positive integer, got {args.workers}")
    if args.retries < 0:
        raise ConfigError(f"--retries must be >= 0, got {args.retries}")
    grid = apply_settings(load_grid(args.preset, args.file), list(args.set))
    out = args.out or Path("runs") / (args.preset or Path(str(args.file)).stem)
    if out.exists() and not out.is_dir():
        raise RunDirError(f"--out '{out}' is a file; give a folder for the sweep")
    cfgs = expand(grid, out)
    p = plan(cfgs, args.redo_damaged)
    analysis_.check(out, grid.analysis)
    _print_plan(out, cfgs, p, args)
    if args.dry_run:
        return 0
    # One sweep per folder: a second would start the same runs (each run's own lock would then
    # refuse them one by one, as failures). The OS drops the lock when the sweep dies.
    (out / WORK).mkdir(parents=True, exist_ok=True)
    lock = results.RunLock(out / WORK, "swept").acquire()
    try:
        p = plan(cfgs, args.redo_damaged)  # planned again, now alone
        for cfg in p.redo:  # asked for: what the damaged folder held goes
            shutil.rmtree(cfg.run_dir())
        return _execute(args, out, grid, cfgs, p)
    finally:
        lock.release()


def _execute(args: SweepArgs, out: Path, grid: Grid, cfgs: list[RunConfig], p: Plan) -> int:
    from ermrl.executors import WORK, execute_local
    from ermrl.progress import SweepProgress
    from ermrl.ray_backend import execute_ray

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
            outcomes = execute_local(p.todo, out, args.workers, args.retries, done, retry, tick,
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
        from ermrl.executors import WORK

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
