"""Experiment trackers beside the run folder's CSV logs: TensorBoard (`--tensorboard`) and
Weights & Biases (`--track wandb`, wandb_tracker.py), behind one `Trackers`.

A tracker is told every eval.csv and train.csv row under its section ('eval', 'train') with the
row's step. A resumed run writes again the rows after its checkpoint, which the killed session
may already have sent; an event file cannot be cut back like a CSV log, so the tracker keeps the
last step it sent of each section (`tb/logged.json`, written once the events are flushed) and
drops a row at or before it: no step is written twice.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from ermrl.core import reading
from ermrl.core.config import RunConfig
from ermrl.core.errors import RunDirError
from ermrl.core.folder import Folder

LOGGED = "logged.json"


class TensorBoard:
    def __init__(self, run_dir: Path) -> None:
        from tensorboardX import SummaryWriter

        # tensorboardX opens its event files by path: the folder is made (or checked not to be
        # a link) here, and the event file's name is new at each start (time and host).
        self.folder = Folder(run_dir).sub("tb").make()
        self.writer = SummaryWriter(str(self.folder.path))
        self.logged = _read_logged(self.folder / LOGGED)

    def log(self, section: str, row: dict[str, Any], step: int) -> None:
        if step <= self.logged.get(section, -1):
            return  # sent before the kill this run resumes from
        for k, v in row.items():
            if k != "step" and isinstance(v, float | int) and not isinstance(v, bool):
                self.writer.add_scalar(f"{section}/{k}", v, step)
        self.writer.flush()
        self.logged[section] = step
        self.folder.write_json(LOGGED, self.logged)

    def close(self) -> None:
        self.writer.close()


def check(run_dir: Path) -> None:
    """Before a resume writes anything: the last steps sent are readable (or none were)."""
    _read_logged(Path(run_dir) / "tb" / LOGGED)


def _read_logged(path: Path) -> dict[str, int]:
    """The last step sent of each section; nothing where none was (a first session)."""
    if reading.regular_size(path) is None:
        return {}
    try:
        got = json.loads(reading.read_text(path))
    except (RunDirError, ValueError, UnicodeDecodeError, RecursionError):
        got = None
    if not (isinstance(got, dict) and all(isinstance(k, str) and isinstance(v, int)
                                          and not isinstance(v, bool) for k, v in got.items())):
        raise RunDirError(f"'{path}' is not what ermrl writes there; delete it (TensorBoard may "
                          "then show the steps since the last checkpoint twice)")
    return got


class Trackers:
    """Every tracker a run logs to, each told every row (each drops what it sent before)."""

    def __init__(self, cfg: RunConfig, run_dir: Path) -> None:
        from ermrl.training.wandb_tracker import Guarded

        self.items: list[Any] = [TensorBoard(run_dir)] if cfg.tensorboard else []
        if cfg.track == "wandb":
            self.items.append(Guarded(cfg, run_dir))

    def log(self, section: str, row: dict[str, Any], step: int) -> None:
        for tracker in self.items:
            tracker.log(section, row, step)

    def close(self) -> None:
        for tracker in self.items:
            tracker.close()
