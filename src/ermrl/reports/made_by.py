"""Who made a folder's runs: how many code versions and how many kinds of CPU, from each run's
config.json provenance and its resumes (report.py's `code` and `cpu` columns), as the report's
status line says it. A run begun by one and resumed under another counts for each."""

from __future__ import annotations

import pandas as pd

from ermrl.reports import report


def _tally(runs: pd.DataFrame, column: str) -> tuple[dict[str, int], int]:
    """Runs per value of a provenance column (a run that resumed under another counts for each),
    and the runs that recorded none."""
    made = runs[runs.status.isin([report.DONE, report.UNFINISHED])]
    seen: dict[str, int] = {}
    for c in made.get(column, pd.Series(dtype=str)).dropna():
        for x in str(c).split(","):
            seen[x] = seen.get(x, 0) + 1
    return {k: n for k, n in seen.items() if k != report.UNKNOWN}, seen.get(report.UNKNOWN, 0)


def cpu_kinds(runs: pd.DataFrame) -> str:
    """How many kinds of CPU made the runs: XLA rounds by the CPU's features, so the same code
    gives other bits on another kind (a rerun matches its run only on the same kind)."""
    known, unknown = _tally(runs, "cpu")
    if not known:
        return (f"CPU: unknown kind for all {unknown} runs (made before config.json recorded the "
                "CPU's features; its model name alone does not tell two kinds apart)."
                if unknown else "")
    text = (f"CPU: {len(known)} kind{'s' if len(known) != 1 else ''} made these runs ("
            + ", ".join(f"features {k}: {n} runs" for k, n in sorted(known.items())) + ")")
    if unknown:
        text += f"; {unknown} runs from before config.json recorded it: kind unknown"
    if len(known) + bool(unknown) > 1:
        text += (". More than one kind of CPU made these runs: each run's numbers are its code's, "
                 "but a rerun matches a run bit for bit only on its own kind")
    return text + "."


def code_versions(runs: pd.DataFrame) -> str:
    """How many code versions made the runs (config.json's provenance, resumes included)."""
    known, unknown = _tally(runs, "code")
    if not known:
        return (f"Code: unknown for all {unknown} runs (made before config.json recorded the code "
                "that made a run)." if unknown else "")
    text = (f"Code: {len(known)} version{'s' if len(known) != 1 else ''} made these runs ("
            + ", ".join(f"source {k[:12]}: {n} runs" for k, n in sorted(known.items())) + ")")
    if unknown:
        text += f"; {unknown} runs from before config.json recorded it: code unknown"
    if len(known) + bool(unknown) > 1:
        text += ". More than one code version made these runs"
    return text + "."
