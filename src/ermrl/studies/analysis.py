"""The declared analysis of a grid: its `[analysis]` table, fixed before the runs, read by the
report's verdicts (verdicts.py). Stdlib only.

    [analysis]
    metric = "last:5"                     # "final", "last:K" (the last K evaluations' mean), "mean_all"
    compare = ["erm > base"]              # planned comparisons within one algorithm and env
    alpha = 0.05                          # the family-wise level (Holm over `compare`)
    stages = [5, 10]                      # optional: a sequential design, seeds per arm at each look
    alphas = [0.01, 0.045]                # the level at each stage
    declared = "before"                   # "before" the runs, or "after" them (post hoc, labelled)

    [analysis.pooled]                     # optional: one test of one pair over every cell
    compare = "erm > base"                # the pair, pooled over every (algorithm, env) cell
    alpha = 0.05                          # two-sided level of the primary pooled test
    by = ["algo", "env"]                  # secondary families: a pooled test per algorithm (Holm
                                          # over them), and per env
    without = ["td3 HalfCheetah-v5"]      # secondary: the pooled test over the other cells

The pooled test itself is reports/pooled.py's; the report computes it only once every planned run
of its cells has finished (no interim look).

A sweep writes the analysis into its results folder (analysis.json, beside sweep.json), so the
report, which reads no grid, finds it. A grid without the table gets the defaults, recorded as
`declared = "none"`, and the report says the analysis was not declared in advance.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ermrl.core import reading
from ermrl.core.config import RANDOM
from ermrl.core.errors import ConfigError, RunDirError

FILE = "analysis.json"
DEFAULT_METRIC = "last:5"
METRIC = re.compile(r"final|mean_all|last:([0-9]+)")
PAIR = re.compile(r"\s*([A-Za-z0-9_-]+)\s*>\s*([A-Za-z0-9_-]+)\s*")
DECLARED = ("before", "after", "none")


@dataclass(frozen=True)
class Pooled:
    compare: tuple[str, str]
    alpha: float = 0.05
    by: tuple[str, ...] = ()  # "algo", "env": one secondary family each
    without: tuple[tuple[str, str], ...] = ()  # (algo, env) cells left out of a secondary test


@dataclass(frozen=True)
class Analysis:
    metric: str = DEFAULT_METRIC
    compare: tuple[tuple[str, str], ...] | None = None  # None: every variant against 'base'
    alpha: float = 0.05
    stages: tuple[int, ...] = ()
    alphas: tuple[float, ...] = ()
    declared: str = "none"
    pooled: Pooled | None = None

    def pairs(self, variants: list[str]) -> list[tuple[str, str]]:
        """The planned family: the declared pairs, or every variant against 'base'."""
        if self.compare is not None:
            return list(self.compare)
        return [(v, "base") for v in variants if v not in ("base", RANDOM)] \
            if "base" in variants else []

    def last_k(self) -> int | None:
        m = METRIC.fullmatch(self.metric)
        return int(m.group(1)) if m and m.group(1) else None

    def describe_metric(self) -> str:
        k = self.last_k()
        if k is not None:
            return f"the mean of each run's last {k} evaluations"
        return ("each run's final evaluation" if self.metric == "final"
                else "the mean of each run's evaluations over all of training")

    def to_json(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["compare"] = None if self.compare is None else [f"{a} > {b}" for a, b in self.compare]
        if self.pooled is None:  # absent, so the analysis.json of folders made before stays equal
            del d["pooled"]
        else:
            d["pooled"] = {"compare": " > ".join(self.pooled.compare), "alpha": self.pooled.alpha,
                           "by": list(self.pooled.by),
                           "without": [f"{a} {e}" for a, e in self.pooled.without]}
        return json.loads(json.dumps({"format": 1, **d}))  # tuples as lists, as read back


def parse(raw: Any, where: str, variants: tuple[str, ...] | None = None) -> Analysis:
    """The `[analysis]` table -> Analysis; one line naming the key for anything wrong.
    `variants`: the grid's, which `compare` may name (None: not checked, for a file of its own)."""
    at = f"{where}: [analysis]"
    if not isinstance(raw, dict):
        raise ConfigError(f"{at} must be a table ([analysis] then KEY = VALUE lines), got {raw!r}")
    known = {"metric", "compare", "alpha", "stages", "alphas", "declared", "pooled"}
    if unknown := sorted(set(raw) - known):
        raise ConfigError(f"{at}: unknown key(s) {', '.join(unknown)}; it has "
                          f"{', '.join(sorted(known))}")
    metric = raw.get("metric", DEFAULT_METRIC)
    m = METRIC.fullmatch(metric) if isinstance(metric, str) else None
    if m is None or (m.group(1) is not None and int(m.group(1)) < 1):
        raise ConfigError(f"{at}: metric must be \"final\", \"mean_all\" or \"last:K\" with K >= 1 "
                          f"(\"last:5\": the mean of each run's last 5 evaluations), got {metric!r}")
    compare = _compare(raw["compare"], at, variants) if "compare" in raw else None
    alpha = _level(raw.get("alpha", 0.05), f"{at}: alpha")
    stages, alphas = raw.get("stages", []), raw.get("alphas", [])
    if not (isinstance(stages, list) and all(_is_int(s) and s >= 2 for s in stages)
            and all(a < b for a, b in itertools.pairwise(stages))):
        raise ConfigError(f"{at}: stages must be increasing seed counts per arm, each >= 2 "
                          f"(stages = [5, 10]), got {stages!r}")
    if not isinstance(alphas, list) or len(alphas) != len(stages):
        raise ConfigError(f"{at}: alphas must give one level per stage ({len(stages)} for stages "
                          f"= {stages}), got {alphas!r}")
    alphas = [_level(a, f"{at}: alphas") for a in alphas]
    declared = raw.get("declared", "before")
    if declared not in ("before", "after"):
        raise ConfigError(f"{at}: declared must be \"before\" (the runs) or \"after\" (post hoc), "
                          f"got {declared!r}")
    pooled = _pooled(raw["pooled"], at, variants) if "pooled" in raw else None
    if pooled is not None and stages:
        raise ConfigError(f"{at}: pooled and stages do not go together (the pooled test has one "
                          "look, once every planned run is done); drop one of them")
    return Analysis(metric, compare, alpha, tuple(stages), tuple(alphas), declared, pooled)


def _pooled(raw: Any, at: str, variants: tuple[str, ...] | None) -> Pooled:
    at = f"{at}.pooled"
    if not isinstance(raw, dict):
        raise ConfigError(f"{at} must be a table ([analysis.pooled] then KEY = VALUE lines), got "
                          f"{raw!r}")
    known = {"compare", "alpha", "by", "without"}
    if unknown := sorted(set(raw) - known):
        raise ConfigError(f"{at}: unknown key(s) {', '.join(unknown)}; it has "
                          f"{', '.join(sorted(known))}")
    if "compare" not in raw or not isinstance(raw["compare"], str):
        raise ConfigError(f"{at}: compare must be one \"variant > variant\" string (compare = "
                          f"\"erm > base\"), got {raw.get('compare')!r}")
    (pair,) = _compare([raw["compare"]], at, variants)
    alpha = _level(raw.get("alpha", 0.05), f"{at}: alpha")
    by = raw.get("by", [])
    if not (isinstance(by, list) and all(b in ("algo", "env") for b in by)
            and len(set(by)) == len(by)):
        raise ConfigError(f"{at}: by must list \"algo\" and/or \"env\" once each (by = "
                          f"[\"algo\", \"env\"]), got {by!r}")
    without = raw.get("without", [])
    cells = [w.split() for w in without] if isinstance(without, list) and all(
        isinstance(w, str) for w in without) else None
    if cells is None or any(len(c) != 2 for c in cells):
        raise ConfigError(f"{at}: without must list cells as \"ALGO ENV\" strings (without = "
                          f"[\"td3 HalfCheetah-v5\"]), got {without!r}")
    return Pooled(pair, alpha, tuple(by), tuple((a, e) for a, e in cells))


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _level(x: Any, what: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not 0 < x < 1:
        raise ConfigError(f"{what} must be a level between 0 and 1 (0.05), got {x!r}")
    return float(x)


def _compare(raw: Any, at: str, variants: tuple[str, ...] | None) -> tuple[tuple[str, str], ...]:
    if not isinstance(raw, list) or not all(isinstance(p, str) for p in raw):
        raise ConfigError(f"{at}: compare must be a list of \"variant > variant\" strings "
                          f"(compare = [\"erm > base\"]), got {raw!r}")
    pairs = []
    for text in raw:
        m = PAIR.fullmatch(text)
        if m is None or m.group(1) == m.group(2):
            raise ConfigError(f"{at}: compare entry {text!r} is not \"variant > other variant\" "
                              "(e.g. \"erm > base\")")
        for v in m.groups():
            if variants is not None and (v not in variants or v == RANDOM):
                raise ConfigError(f"{at}: compare entry {text!r} names '{v}', which is not a "
                                  f"learner variant of this grid ({', '.join(variants)})")
        if (m.group(1), m.group(2)) in pairs or (m.group(2), m.group(1)) in pairs:
            raise ConfigError(f"{at}: compare names the pair in {text!r} twice (\"a > b\" and "
                              "\"b > a\" are one two-sided test)")
        pairs.append((m.group(1), m.group(2)))
    return tuple(pairs)


def check(out: Path, analysis: Analysis) -> None:
    """A folder whose runs were planned under another declared analysis is refused: the plan may
    not change under its runs (a folder with the defaults only may get a declared one)."""
    path = out / FILE
    if not path.is_file():
        return
    try:
        old = json.loads(reading.read_text(path))
    except (OSError, ValueError, RecursionError, ConfigError):
        return  # unreadable: written anew
    if old != analysis.to_json() and isinstance(old, dict) and old.get("declared") != "none":
        raise ConfigError(f"'{path}' declares another analysis than this grid's; the plan of "
                          "runs already made may not change: sweep into another --out, or delete "
                          "that file if the new plan is meant")


def write(out: Path, analysis: Analysis) -> None:
    """analysis.json in a sweep's folder, beside sweep.json (after check)."""
    from ermrl.core.folder import Folder

    check(out, analysis)
    Folder(out).write_json(FILE, analysis.to_json())


def _text(path: Path, where: str) -> str:
    """The file's text: a plain file of bounded size (a results folder may be anyone's)."""
    try:
        return reading.read_text(path)
    except OSError as e:
        raise ConfigError(f"--analysis {where} cannot be read ({e.strerror})") from None
    except (RunDirError, UnicodeDecodeError) as e:
        raise ConfigError(f"--analysis {where} cannot be read ({e})") from None


def read(path: Path) -> Analysis:
    """analysis.json (or a grid file's [analysis] table, for `ermrl report --analysis`)."""
    where = f"'{path}'"
    text = _text(path, where)
    if path.suffix == ".toml":
        import tomllib

        try:
            raw = tomllib.loads(text).get("analysis")
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{where} is not valid TOML: {e}") from None
        if raw is None:
            raise ConfigError(f"{where} has no [analysis] table")
        return parse(raw, where)
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"{where} is not valid JSON: {e}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{where} is not an analysis (a JSON object)")
    declared = raw.get("declared")
    body = {k: v for k, v in raw.items() if k not in ("format", "declared")}
    if body.get("compare") is None:
        body.pop("compare", None)
    if body.get("pooled") is None:
        body.pop("pooled", None)
    got = parse(body, where)
    if declared not in DECLARED:
        raise ConfigError(f"{where}: declared must be one of {', '.join(DECLARED)}, got "
                          f"{declared!r}")
    return dataclasses.replace(got, declared=declared)


def for_folder(out: Path) -> Analysis:
    """The analysis a results folder declares, else the defaults (declared 'none')."""
    path = Path(out) / FILE
    return read(path) if path.is_file() else Analysis()
