"""Why a run folder cannot be trusted: an unreadable config.json, fields of the wrong type or
range, a garbled eval.csv row, DONE without evaluations. A run folder may come from anyone (a
colleague's, a paper's repository), so the sweep and the report ask here before they read one;
a damaged run is listed with its reason and shown nowhere else. No JAX.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from ermrl.core import reading
from ermrl.core.errors import RunDirError
from ermrl.core.results import CONFIG, EVAL, is_done


def damage(run_dir: Path) -> str | None:
    """Why a run folder cannot be trusted (None if it can): an unreadable config.json, a garbled
    eval.csv row, DONE without evaluations. A partial last row of an unfinished run is not
    damage: a kill can leave one, and a resume cuts it."""
    d = Path(run_dir)
    try:
        info = json.loads(reading.read_text(d / CONFIG))
        if not isinstance(info, dict) or not isinstance(info.get("config"), dict) \
                or "algo" not in info["config"] or "env" not in info["config"]:
            return f"{CONFIG} holds no run config"
    except RunDirError:
        return f"{CONFIG} is not a plain file of at most {reading.JSON_LIMIT // 2**20} MiB"
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
        return f"{CONFIG} cannot be read ({type(e).__name__}: {str(e)[:60]})"
    if (why := _field_damage(info)) is not None:
        return why
    done, path = is_done(d), d / EVAL
    size = reading.regular_size(path)
    if size is None and (path.exists() or path.is_symlink()):
        return f"{EVAL} is not a plain file"
    if size is None:
        return f"DONE but no {EVAL}" if done else None
    if size > reading.CSV_LIMIT:
        return f"{EVAL} is larger than {reading.CSV_LIMIT // 2**20} MiB"
    return _eval_damage(path, done)


def manifest_damage(raw: Any) -> str | None:
    """Why a sweep's manifest (sweep.json) cannot be read as one: the report takes the runs it
    lists, with their algorithm, variant, env and seed, from there."""
    runs = raw.get("runs") if isinstance(raw, dict) else None
    if not isinstance(runs, dict):
        return "it lists no runs"
    for name, m in runs.items():
        if not (isinstance(m, dict) and all(isinstance(m.get(k), str) for k in
                                            ("algo", "variant", "env"))
                and all(isinstance(m.get(k), int) and not isinstance(m.get(k), bool)
                        for k in ("seed", "total_steps"))):
            return f"its entry for {name[:60]!r} is not a run's"
    return None


def _field_damage(info: dict[str, Any]) -> str | None:
    """The fields a report reads from config.json, by type and range: a folder someone else
    made may hold anything there."""
    c = info["config"]
    texts = {"algo": c.get("algo"), "env": c.get("env"), "variant": info.get("variant", ""),
             "name": info.get("name", "")}
    for key, v in texts.items():
        if not isinstance(v, str) or (key in ("algo", "env") and not v) or "\0" in v:
            return f"{CONFIG}: {key} is not a text"
    for key in ("seed", "total_steps"):
        v = c.get(key, 0)
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**63:
            return f"{CONFIG}: {key} is not an integer in [0, 2**63 - 1]"
    return None


def _eval_damage(path: Path, done: bool) -> str | None:
    try:
        with path.open(newline="") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        return f"{EVAL} cannot be read ({type(e).__name__})"
    if not rows or rows[0][:2] != ["step", "mean_return"]:
        return f"{EVAL} has no header" if rows or done else None
    for i, row in enumerate(rows[1:], start=2):
        last = i == len(rows)
        try:
            if len(row) != len(rows[0]):
                raise ValueError
            int(row[0]), float(row[1])
        except ValueError:
            if last and not done:
                break
            return f"{EVAL} line {i} is garbled"
    if done and len(rows) < 2:
        return f"DONE but {EVAL} has no evaluations"
    return None
