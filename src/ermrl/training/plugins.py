"""Kinds from the user's own package: `--algo package.module:NAME` names an `AlgoSpec`,
`--replay package.module:NAME` a `ReplaySpec` or a `SamplerSpec` (one buffer over it), and
`--erm.within-buffer package.module:NAME` a `SamplerSpec` inside each of ERM's buffers
(docs/extending.md). Loaded as a 'module:Class' env is: the module is imported and NAME read
from it.

A loaded declaration joins the registry under its import path (`algos.ALGOS`, `replay.REPLAYS`,
`replay.SAMPLERS`), so from then on it is looked up like a built-in and nothing else in ermrl
asks where it came from. Its settings group, if it declares one, becomes a field of the run's
config class (`core.config.with_groups`): `--NAME.*` on the CLI, `NAME` in config.json and in a
grid's tables.

Importing runs the module's code. A path the user gave (the command line, their grid, their
Python) is imported; a path read from a run folder (resume, a sweep's existing folders) only
when the user allowed its module (`allowed`, the commands' --allow-import), as for envs.
"""

from __future__ import annotations

import dataclasses
import importlib
from typing import Any

from ermrl.algos import ALGOS, AlgoSpec
from ermrl.core.config import (
    LEARNERS,
    RunConfig,
    from_dict,
    is_import_path,
    kind_name,
    to_dict,
    with_groups,
)
from ermrl.core.errors import ConfigError
from ermrl.replay import REPLAYS, SAMPLERS, ReplaySpec, SamplerSpec
from ermrl.replay.kinds import single_buffer

RUN_FIELDS = frozenset(f.name for f in dataclasses.fields(RunConfig))
GROUPS: dict[str, type] = {}  # the settings groups of the kinds loaded in this process

# Where a config names a kind: (its key path in config.json, the flag, what it may name).
PLACES = (("algo",), "--algo"), (("replay",), "--replay"), (("erm", "within_buffer"),
                                                              "--erm.within-buffer")


def names(config: dict[str, Any]) -> list[tuple[str, str]]:
    """(flag, import path) for each kind a config dict names by import path."""
    out = []
    for keys, flag in PLACES:
        v: Any = config
        for k in keys:
            v = v.get(k) if isinstance(v, dict) else None
        if isinstance(v, str) and is_import_path(v):
            out.append((flag, v))
    return out


def _import(path: str, flag: str, allowed: tuple[str, ...] | None, where: str) -> Any:
    module, _, attr = path.partition(":")
    if allowed is not None and module not in allowed:
        raise ConfigError(f"{where} names {flag} {path!r}, which would import the module "
                          f"{module!r} and run its code; ermrl imports a run folder's code only "
                          f"on your word: add --allow-import {module} if you trust it")
    try:
        mod = importlib.import_module(module)
    except ImportError as e:
        raise ConfigError(f"{flag} {path!r}: cannot import {module!r} ({e}); install its "
                          "package or put its folder on PYTHONPATH") from None
    except Exception as e:  # its own code failed (a SyntaxError, a raise at import)
        raise ConfigError(f"{flag} {path!r}: importing {module!r} failed: {type(e).__name__}: "
                          f"{str(e)[:200]}") from None
    if not hasattr(mod, attr):
        raise ConfigError(f"{flag} {path!r}: module {module!r} has no {attr!r}")
    return getattr(mod, attr)


def _check_spec(spec: Any, path: str, flag: str) -> None:
    wanted = {"--algo": (AlgoSpec,), "--replay": (ReplaySpec, SamplerSpec),
              "--erm.within-buffer": (SamplerSpec,)}[flag]
    if not isinstance(spec, wanted):
        raise ConfigError(f"{flag} {path!r} is a {type(spec).__name__}, not "
                          f"{' or '.join(w.__name__ for w in wanted)} (docs/extending.md)")
    name = kind_name(path)
    if spec.name != name:
        raise ConfigError(f"{flag} {path!r} declares the name {spec.name!r}; its folders and "
                          f"reports call it {name!r} (the NAME after ':', in lower case), so "
                          f"the two must agree: name it {name!r} or import it under another NAME")
    if name in (*LEARNERS, "random", *REPLAYS, *SAMPLERS):
        raise ConfigError(f"{flag} {path!r}: {name!r} is a built-in's name; give yours another")
    group = _group(spec)
    if group is not None and group[0] not in _reads(spec):
        raise ConfigError(f"{flag} {path!r} declares settings but does not read the group "
                          f"{group[0]!r} (AlgoSpec.group, SamplerSpec.groups)")


def _reads(spec: AlgoSpec | ReplaySpec | SamplerSpec) -> frozenset[str]:
    if isinstance(spec, AlgoSpec):
        return frozenset({spec.group} if spec.group else ())
    if isinstance(spec, SamplerSpec):
        return spec.groups
    return frozenset({spec.name})  # a replay's groups depend on its settings: trusted here


def _group(spec: AlgoSpec | ReplaySpec | SamplerSpec) -> tuple[str, type] | None:
    return None if spec.settings is None else (spec.name, spec.settings)


def _registered(path: str, flag: str) -> AlgoSpec | ReplaySpec | SamplerSpec | None:
    if flag == "--algo":
        return ALGOS.get(path)
    # a sampler under --replay is registered as both: its group is the sampler's
    if flag == "--replay" and path in SAMPLERS and path not in REPLAYS:
        REPLAYS[path] = single_buffer(path)  # loaded first for --erm.within-buffer
    return SAMPLERS.get(path) or (REPLAYS.get(path) if flag == "--replay" else None)


def _register(path: str, spec: AlgoSpec | ReplaySpec | SamplerSpec, flag: str) -> None:
    if isinstance(spec, AlgoSpec):
        ALGOS[path] = spec
    elif isinstance(spec, ReplaySpec):
        REPLAYS[path] = spec
    else:
        SAMPLERS[path] = spec
        if flag == "--replay":  # one buffer over it
            REPLAYS[path] = single_buffer(path)


def check_consent(config: dict[str, Any], allowed: tuple[str, ...], where: str) -> None:
    """A run folder's config names code to import (its 'module:Class' env, its kinds from
    someone's package): refuse, naming every module at once, unless `allowed` has them all."""
    env = config.get("env")
    named = [(f"the env {env!r}", env.partition(":")[0])] if isinstance(env, str) and (
        ":" in env) else []
    named += [(f"{flag} {path!r}", path.partition(":")[0]) for flag, path in names(config)
              if _registered(path, flag) is None]  # imported here already: by the user's word
    if missing := [(what, m) for what, m in named if m not in allowed]:
        modules = list(dict.fromkeys(m for _, m in missing))
        them = "the module" if len(modules) == 1 else "the modules"
        raise ConfigError(f"{where} names {' and '.join(w for w, _ in missing)}, which would "
                          f"import {them} {', '.join(map(repr, modules))} and run its code; ermrl "
                          "imports a run folder's code only on your word: add --allow-import "
                          f"{' '.join(modules)} if you trust it")


def load(config: dict[str, Any], allowed: tuple[str, ...] | None = None,
         where: str = "the config") -> type[RunConfig]:
    """Import and register the kinds a config dict names by import path (those of modules in
    `allowed` only, unless it is None: the user's own config); the config class they make."""
    groups: dict[str, type] = {}
    for flag, path in names(config):
        spec = _registered(path, flag)
        if spec is None:  # imported once per process; the first import asked for consent
            spec = _import(path, flag, allowed, where)
            _check_spec(spec, path, flag)
            _register(path, spec, flag)
        if (g := _group(spec)) is not None:
            if GROUPS.get(g[0], g[1]) is not g[1]:
                raise ConfigError(f"{flag} {path!r} declares the settings group {g[0]!r}, which "
                                  "another kind loaded here declares too; give it another NAME")
            groups[g[0]] = g[1]
            GROUPS[g[0]] = g[1]
    try:
        return with_groups(tuple(sorted(groups.items(), key=lambda g: g[0])))
    except ValueError as e:
        raise ConfigError(str(e)) from None


def load_all(configs: list[dict[str, Any]], where: str) -> type[RunConfig]:
    """The config class with the settings groups of every kind these configs name (a grid's
    algorithms and variants), each loaded; the user's own (a grid they named)."""
    groups: dict[str, type] = {}
    for config in configs:
        default = load(config, where=where)()
        groups |= {f.name: type(getattr(default, f.name)) for f in dataclasses.fields(default)
                   if f.name not in RUN_FIELDS}
    return with_groups(tuple(sorted(groups.items(), key=lambda g: g[0])))


def own_fields(config: dict[str, Any]) -> dict[str, Any]:
    """A config dict without the settings groups of kinds it does not name (a grid's merged
    settings carry every plugin's group; each run gets its own kinds' only)."""
    keep = {f.name for f in dataclasses.fields(load(config))}
    return {k: v for k, v in config.items() if k in keep or k not in GROUPS}


def known(config: dict[str, Any]) -> type[RunConfig] | None:
    """The config class of kinds already loaded in this process (never imports); None if the
    config names one that is not."""
    registered = {**ALGOS, **REPLAYS, **SAMPLERS}
    if any(path not in registered for _, path in names(config)):
        return None
    return load(config)


def config_from_dict(config: dict[str, Any], allowed: tuple[str, ...] | None = None,
                     where: str = "the config") -> RunConfig:
    """`core.config.from_dict` with the kinds it names loaded (see `load` for `allowed`)."""
    return from_dict(config, load(config, allowed, where))


def complete(cfg: RunConfig) -> RunConfig:
    """A config built in Python that names kinds of the user's package: loaded, and given their
    settings groups' defaults where it lacks them (the same config otherwise)."""
    d = to_dict(cfg)
    cls = load(d)
    return cfg if type(cfg) is cls else from_dict(d, cls)


def configure(**fields: Any) -> RunConfig:
    """A RunConfig in Python that may name kinds of your own package and set their groups:
    `configure(algo="crossq:CROSSQ", crossq=CrossQConfig(critic_width=512), total_steps=...)`
    (`ermrl.configure`)."""
    return load(fields, where="configure()")(**fields)


def modules(config: dict[str, Any]) -> tuple[str, ...]:
    """The modules a config dict's kinds import."""
    return tuple(path.partition(":")[0] for _, path in names(config))
