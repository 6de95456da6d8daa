"""Applying a RunConfig's checks (`validate`): each refusal is one line that
names the flag and what it needs. Types first (typecheck.py), then each field's own constraint,
written beside the field in config.py (`checked(default, Check)`), then what only a combination of
fields or the machine can refuse.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

from ermrl.core.config import RANDOM, VARIANTS, RunConfig
from ermrl.core.errors import ConfigError
from ermrl.core.typecheck import check_types


def _check(ok: bool, flag: str, why: str) -> None:
    if not ok:
        raise ConfigError(f"--{flag.replace('_', '-')} {why}")


def _shown(v: Any) -> str:
    return repr(v) if isinstance(v, str) else str(list(v)) if isinstance(v, tuple) else str(v)


def check_fields(obj: Any, prefix: str = "") -> None:
    """Every field's Check, nested groups (--td3.*, --erm.*, ...) included, in field order."""
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            check_fields(v, f"{prefix}{f.name}.")
        elif (c := f.metadata.get("check")) is not None and v is not None:
            _check(c.ok(v), prefix + f.name, f"{c.needs}, got {_shown(v)}")


def validate(cfg: RunConfig) -> None:
    """Refuse bad values up front, before anything is written; one line naming the flag."""
    check_types(cfg)
    check_fields(cfg)
    c = cfg
    _check(c.sac.log_std_min < c.sac.log_std_max, "sac.log_std_min",
           "must be below --sac.log-std-max")
    _check(c.algo != RANDOM or (c.replay, c.explore) == VARIANTS["base"], "algo",
           "random acts uniformly at random: it takes no --replay, --explore or --erm")
    _check_cpu(c.cpu)


def _check_cpu(cpu: int | str | None) -> None:
    """The one check that asks the machine: which cores this process may use."""
    if cpu is None or cpu == "auto":
        return
    _check(hasattr(os, "sched_setaffinity"), "cpu", "needs Linux (sched_setaffinity); leave it "
           "unset here")
    cores = sorted(os.sched_getaffinity(0))
    _check(cpu in cores, "cpu", f"must be one of the cores this process may use "
           f"({', '.join(map(str, cores))}), got {cpu}")
