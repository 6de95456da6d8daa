"""The current folder is never on the import path by accident.

`python -m ermrl.cli` (and every sweep worker, `python -m ermrl.studies.worker`) starts with the
current folder first on sys.path, and an empty PYTHONPATH entry adds it too: a run folder or a
download that ships `gymnasium.py` or a module its config.json names would then be imported
from there. `drop_implicit_cwd` removes those entries; a folder the user put on PYTHONPATH by
name (`PYTHONPATH=.` or a path) stays.
"""

from __future__ import annotations

import os
import sys


def drop_implicit_cwd() -> None:
    cwd = os.path.realpath(os.getcwd())
    named = {os.path.realpath(p) for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p}
    sys.path[:] = [p for p in sys.path
                   if not (p == "" or os.path.realpath(p) == cwd) or os.path.realpath(p or ".")
                   in named]
