"""Checks of a grid file's fields and of its `[variants.NAME]` tables (sweep.py reads grids):
each refusal is one line naming the table and the key. Stdlib only.
"""

from __future__ import annotations

from typing import Any

from ermrl.config import VARIANT_NAME, VARIANTS
from ermrl.errors import ConfigError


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
        if name == "random" or VARIANT_NAME.fullmatch(name) is None:
            raise ConfigError(f"{at}: a variant's name must be lower-case letters, digits, '-' "
                              "or '_', start with a letter and not be 'random'")
        if missing := [k for k in ("replay", "explore") if k not in table]:
            raise ConfigError(f"{at} needs {' and '.join(missing)} (e.g. replay = \"erm\", "
                              "explore = \"an2n\")")
        custom[name] = table
    return custom
