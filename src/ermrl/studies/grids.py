"""Grids of runs: a preset or TOML file -> one RunConfig per (env, seed, algorithm, variant).

A grid file names `algos`, `variants`, `envs`, `seeds`, `random` (add the random-policy row), its
declared `[analysis]` (analysis.py: the metric and comparisons the report's verdicts use) and
an `[overrides]` table of RunConfig fields (nested tables for td3, sac, erm and an2n). `variants`
is a list of built-in names (config.VARIANTS) or a table of tables: `[variants.erm]` runs a
built-in (its table may pin settings, not change its replay or exploration); `[variants.NAME]`
with `replay`, `explore` and any overrides defines a custom variant, whose name the run folders,
config.json and the report's rows carry. Each refusal is one line naming the table and the key.
Each run gets its own folder `<out>/<run name>`; sweep.py plans and runs them.
"""

from __future__ import annotations

import collections
import dataclasses
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from ermrl.core.config import LEARNERS, RANDOM, VARIANT_NAME, VARIANTS, RunConfig, to_dict
from ermrl.core.errors import ConfigError
from ermrl.core.fields import SEED, is_import_path
from ermrl.studies import analysis as analysis_
from ermrl.studies.analysis import Analysis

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
        where, name = f"preset '{preset}'", preset
    else:
        assert file is not None
        if not file.is_file():
            raise ConfigError(f"--file '{file}' does not exist")
        text, where, name = file.read_text(), f"'{file}'", file.stem
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{where} is not valid TOML: {e}") from None
    except RecursionError:
        raise ConfigError(f"{where} nests its arrays or tables too deep to read") from None
    return parse_grid(raw, where, name)


def parse_grid(raw: dict[str, Any], where: str = "grid", name: str = "grid") -> Grid:
    """`name` (the preset's, or the grid file's stem) groups the runs in a tracker."""
    known = {f.name for f in dataclasses.fields(Grid)} - {"custom"} | {"track"}
    if unknown := sorted(set(raw) - known):
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; "
                          f"a grid has {', '.join(sorted(known))}")
    check_shapes(raw, where)
    if "track" in raw:  # a table of its own in the file; every run's settings here
        raw = {**raw, "overrides": with_tracking(raw.get("overrides", {}), raw["track"], where,
                                                 name)}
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
    if (pooled := grid.analysis.pooled) is not None and (bad := [
            f"{a} {e}" for a, e in pooled.without if a not in grid.algos or e not in grid.envs]):
        raise ConfigError(f"{where}: [analysis.pooled] without names {', '.join(bad)}, not a "
                          "cell of this grid (an algorithm of algos and an env of envs)")
    if not grid.envs or not (grid.algos or grid.random):
        raise ConfigError(f"{where}: needs at least one env and one algorithm (or random = true)")
    if bad := [v for v in grid.variants if v not in VARIANTS and v not in custom]:
        raise ConfigError(f"{where}: unknown variant(s) {', '.join(map(str, bad))}; choose from "
                          f"{', '.join(VARIANTS)} or define one as a [variants.NAME] table")
    if bad := [a for a in grid.algos if a not in LEARNERS and not is_import_path(a)]:
        raise ConfigError(f"{where}: unknown algorithm(s) {', '.join(bad)}; choose from "
                          f"{', '.join(LEARNERS)} or give an import path 'package.module:NAME' "
                          "(and random = true for the random row)")
    if not all(isinstance(s, int) and not isinstance(s, bool) and SEED.ok(s) for s in grid.seeds):
        raise ConfigError(f"{where}: seeds must be integers in [0, 2**63 - 1], got "
                          f"{list(grid.seeds)}")
    return grid


TRACK_KEYS = ("wandb", "project", "entity", "group")


def track(table: Any, where: str, name: str) -> dict[str, Any]:
    """A grid's `[track]` (wandb = true, project, entity, group) as run settings: W&B's group
    is the grid's name unless the table names one."""
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: [track] must be a table (wandb = true, project = ...), "
                          f"got {table!r}"[:200])
    if bad := sorted(set(table) - set(TRACK_KEYS)):
        raise ConfigError(f"{where}: [track] has no key {', '.join(bad)}; it takes "
                          f"{', '.join(TRACK_KEYS)}"[:300])
    if not isinstance(table.get("wandb", False), bool):
        raise ConfigError(f"{where}: [track] wandb must be true or false, got "
                          f"{table['wandb']!r}"[:200])
    if not table.get("wandb", False):
        return {}
    group = {k: table[k] for k in ("project", "entity") if k in table}
    return {"track": "wandb", "wandb": {**group, "group": table.get("group", name[:128])}}


def with_tracking(overrides: dict[str, Any], table: Any, where: str, name: str,
                  ) -> dict[str, Any]:
    """The overrides with a [track] table's settings; [overrides.wandb] may say more, and
    [track] has the last word."""
    tracking = track(table, where, name)
    if "wandb" in tracking:
        tracking["wandb"] = {**overrides.get("wandb", {}), **tracking["wandb"]}
    return {**overrides, **tracking}


def apply_settings(grid: Grid, settings: list[str]) -> Grid:
    """`--set total_steps=20000 --set an2n.gate=threshold`: values are read as TOML values
    (a bare word is a string)."""
    overrides = _deep_copy(grid.overrides)
    for item in settings:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set needs KEY=VALUE, got '{item[:80]}'")
        if len(key) > 200 or key.count(".") > 3:  # the deepest setting is group.field
            raise ConfigError(f"--set key '{key[:80]}' is no setting (a name, or group.name)")
        try:
            parsed = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            parsed = value
        except RecursionError:
            raise ConfigError(f"--set {key}: the value nests too deep to read") from None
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


MAX_RUNS = 10_000  # a sweep's default ceiling: the paper's grid is 140


def count_runs(grid: Grid) -> int:
    """How many runs the grid expands to, without expanding it."""
    per_seed_env = len(grid.algos) * len(grid.variants) + (1 if grid.random else 0)
    return len(grid.seeds) * len(grid.envs) * per_seed_env


def expand(grid: Grid, out: Path, max_runs: int = MAX_RUNS) -> list[RunConfig]:
    """One config per run, seed-major (every variant of seed 0 first), random runs first; a
    grid of more than max_runs runs is refused before any is made."""
    if (n := count_runs(grid)) > max_runs:
        raise ConfigError(f"the grid expands to {n:,} runs, more than --max-runs {max_runs:,}; "
                          "give fewer seeds, envs, algos or variants, or raise --max-runs")
    if forbidden := sorted({*IDENTITY, "replay", "explore"} & set(grid.overrides)):
        raise ConfigError(f"the grid's overrides may not set {', '.join(forbidden)}: "
                          "use algos, envs, seeds and variants")
    if "cpu" in grid.overrides:
        raise ConfigError(f"the grid's overrides (or --set) {NO_CPU}")
    from ermrl.training import plugins  # the kinds the grid names from the user's package

    named = [{"algo": a} for a in grid.algos] + [
        {"replay": t.get("replay"), "erm": t.get("erm")} for t in grid.custom.values()] + [
        {"erm": grid.overrides.get("erm")}]
    base = _merge(to_dict(plugins.load_all(named, "the grid")()), grid.overrides,
                  "the grid's [overrides]")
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
    from ermrl.training.kinds import validate  # the kinds' own checks too

    cfgs = []
    for v, cell in cells:
        settings, at = per_variant[v]
        try:
            cfg = plugins.config_from_dict(plugins.own_fields(
                {**settings, **cell, "progress": False}))
            cfg = dataclasses.replace(cfg, out=out / cfg.name)
            validate(cfg)
        except (TypeError, ValueError, ConfigError) as e:
            raise ConfigError(f"{at} does not make a valid config: {e}") from None
        cfgs.append(cfg)
    _check_names([c.name for c in cfgs])
    _check_envs({c.env for c in cfgs})
    return cfgs


def _check_names(names: list[str]) -> None:
    if twice := sorted(n for n, k in collections.Counter(names).items() if k > 1):
        raise ConfigError(f"the grid makes two runs named {twice[0]!r} (two kinds of one NAME, "
                          "e.g. a:CROSSQ and b:CROSSQ): they would share a folder; rename one")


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


def check_shapes(raw: dict[str, Any], where: str) -> None:
    examples = {"algos": '["sac"]', "envs": '["Hopper-v5"]', "seeds": "[0, 1]"}
    for k, example in examples.items():
        if k in raw and not (isinstance(raw[k], list)
                             and all(isinstance(x, int if k == "seeds" else str) for x in raw[k])):
            kind = "integers" if k == "seeds" else "strings"
            raise ConfigError(f"{where}: {k} must be a list of {kind} ({k} = {example}), got "
                              f"{raw[k]!r}")
    if "variants" in raw and not (isinstance(raw["variants"], dict) or (
            isinstance(raw["variants"], list) and all(isinstance(v, str) for v in raw["variants"]))):
        raise ConfigError(f"{where}: variants must be a list of names (variants = [\"base\", "
                          f"\"erm\"]) or [variants.NAME] tables, got {raw['variants']!r}")
    if "random" in raw and not isinstance(raw["random"], bool):
        raise ConfigError(f"{where}: random must be true or false, got {raw['random']!r}")
    if "overrides" in raw and not isinstance(raw["overrides"], dict):
        raise ConfigError(f"{where}: overrides must be a table ([overrides] then KEY = VALUE "
                          f"lines), got {raw['overrides']!r}")


# Keys a variant table may not set: they are the grid's axes or the run's identity.
IDENTITY = ("algo", "env", "seed", "out", "variant_name", "overwrite")
# A sweep places each worker on a core itself: `cpu = 3` for every run would put them all on one.
NO_CPU = ("may not set cpu: a sweep holds each worker to a core of its own (--no-pin-cores "
          "leaves them free)")


def custom_variants(tables: dict[str, Any], where: str) -> dict[str, dict[str, Any]]:
    """`[variants.NAME]` tables -> {NAME: table}. A built-in's table may only pin settings."""
    custom = {}
    for name, table in tables.items():
        at = f"{where}: [variants.{name}]"
        if not isinstance(table, dict):
            raise ConfigError(f"{at} must be a table (replay = ..., explore = ..., overrides), "
                              f"got {table!r}")
        if bad := sorted(set(IDENTITY) & set(table)):
            raise ConfigError(f"{at} may not set {', '.join(bad)}: use the grid's algos, envs "
                              "and seeds")
        if "cpu" in table:
            raise ConfigError(f"{at} {NO_CPU}")
        if name in VARIANTS:  # may pin settings (the method's written out), not change its pair
            pair = (table.get("replay", VARIANTS[name][0]), table.get("explore", VARIANTS[name][1]))
            if pair != VARIANTS[name]:
                raise ConfigError(f"{at}: '{name}' is a built-in variant ({VARIANTS[name][0]} "
                                  f"replay, {VARIANTS[name][1]} exploration); give a variant "
                                  "with other replay or exploration another name")
            custom[name] = table
            continue
        if name == RANDOM or VARIANT_NAME.fullmatch(name) is None:
            raise ConfigError(f"{at}: a variant's name must be lower-case letters, digits, '-' "
                              "or '_', start with a letter and not be 'random'")
        if missing := [k for k in ("replay", "explore") if k not in table]:
            raise ConfigError(f"{at} needs {' and '.join(missing)} (e.g. replay = \"erm\", "
                              "explore = \"an2n\")")
        custom[name] = table
    return custom
