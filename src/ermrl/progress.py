"""A live progress bar (steps/s, ETA, last eval return) that stays quiet off a terminal."""

from __future__ import annotations

import sys
from types import TracebackType

from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.progress import Progress as RichProgress


class Progress:
    def __init__(self, total: int, enabled: bool = True, every: int = 250) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self.total, self.every, self.bar, self.task = total, every, None, None

    def __enter__(self) -> Progress:
        if self.enabled:
            self.bar = RichProgress(
                TextColumn("[bold]train"), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[sps]:>6.0f} steps/s"), TimeElapsedColumn(),
                TextColumn("eta"), TimeRemainingColumn(),
                TextColumn("last eval {task.fields[ret]}"), transient=False,
            )
            self.bar.start()
            self.task = self.bar.add_task("train", total=self.total, sps=0.0, ret="-")
        return self

    def advance(self, step: int, last_eval: float) -> None:
        if self.bar is None or (step % self.every and step != self.total):
            return
        speed = self.bar.tasks[0].speed or 0.0
        ret = "-" if last_eval != last_eval else f"{last_eval:.1f}"
        self.bar.update(self.task, completed=step, sps=speed, ret=ret)

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.bar is not None:
            self.bar.stop()
