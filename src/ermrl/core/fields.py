"""The constraint vocabulary of settings: each dataclass field carries its own `Check`
(`checked(default, Check)`), written beside the field; checks.py applies them. Stdlib only."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class Check:
    """What one field's value must satisfy; None (an unset option) always does."""

    ok: Callable[[Any], bool]
    needs: str
    """The refusal's words after the flag: '--gamma must be in [0, 1], got 1.5'."""


def checked(default: Any, check: Check) -> Any:
    return field(default=default, metadata={"check": check})


def at_least(lo: float) -> Check:
    return Check(lambda v: v >= lo, f"must be >= {lo}")


def above(lo: float) -> Check:
    return Check(lambda v: v > lo, f"must be > {lo}")


def within(lo: float, hi: float, left: str = "[", right: str = "]") -> Check:
    """lo..hi, each end closed ('[', ']') or open ('(', ')'); NaN is never within."""
    def ok(v: float) -> bool:
        return (v >= lo if left == "[" else v > lo) and (v <= hi if right == "]" else v < hi)

    return Check(ok, f"must be in {left}{lo}, {hi}{right}")


POSITIVE = Check(lambda v: v > 0, "must be a positive integer")
POSITIVE_NUMBER = Check(lambda v: v > 0 and math.isfinite(v), "must be a positive number")
AT_LEAST_0, UNIT = at_least(0), within(0, 1)
SEED = Check(lambda v: 0 <= v < 2**63, "must be in [0, 2**63 - 1]")  # JAX takes a C long
WIDTHS = Check(lambda v: len(v) > 0 and all(h > 0 for h in v), "needs one or more positive widths")
STEPS = Check(lambda v: all(s >= 0 for s in v), "needs steps >= 0")
# Bounds that keep the work finite: an n-step window folds n rewards per stored step (a window
# longer than every episode changes nothing), and an evaluation plays whole episodes.
ENV_ID = Check(lambda v: 0 < len(v) <= 200 and v.isprintable(),
               "must be 1-200 printable characters (a gymnasium id or module:Class)")
N_STEP = Check(lambda v: 1 <= v <= 100_000, "must be in [1, 100000]")
EPISODE_STEPS = Check(lambda v: 1 <= v <= 10_000_000, "must be in [1, 10000000]")


IMPORT_PATH = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*")


def is_import_path(kind: str) -> bool:
    """'package.module:NAME': a kind declared in the user's own package (docs/extending.md)."""
    return isinstance(kind, str) and IMPORT_PATH.fullmatch(kind) is not None


def kind_check(builtin: tuple[str, ...]) -> Check:
    """A kind's field: a built-in name, or an import path that training/plugins.py loads."""
    return Check(lambda v: v in builtin or is_import_path(v),
                 f"must be one of {', '.join(builtin)} or an import path "
                 "'package.module:NAME' (docs/extending.md)")
