"""Live progress bars (a run: steps/s, ETA, last eval; a sweep: runs, ETA) that stay quiet off a
terminal."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any

from rich.console import Console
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
        self.total, self.every = total, every
        self.bar: RichProgress | None = None
        self.task: Any = None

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


def _hms(seconds: float) -> str:
    s = int(max(seconds, 0))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class SweepProgress:
    """Whole-sweep progress: one line per finished run (always) and a live bar on a terminal.

    The ETA counts environment steps, finished and in flight (read from each running run's
    train.csv), so it moves while long runs are still going; random-policy runs cost ~nothing
    and are not counted."""

    def __init__(self, total_runs: int, cost: dict[str, int],
                 steps_of: Callable[[str], int]) -> None:
        self.total_runs, self.cost, self.steps_of = total_runs, cost, steps_of
        self.total_steps = max(sum(cost.values()), 1)
        self.finished, self.failed, self.done_steps = 0, 0, 0
        self.t0 = time.perf_counter()
        self.console = Console(stderr=False)
        self.bar = None
        if sys.stdout.isatty():
            self.bar = RichProgress(TextColumn("[bold]sweep"), BarColumn(),
                                    TextColumn("{task.fields[runs]}"), TimeElapsedColumn(),
                                    TextColumn("eta {task.fields[eta]}"), console=self.console)
            self.task = self.bar.add_task("sweep", total=self.total_steps, runs="", eta="-")
            self.bar.start()

    def eta(self, steps: int) -> str:
        elapsed = time.perf_counter() - self.t0
        if steps <= 0 or elapsed < 1:
            return "-"
        return _hms(elapsed * (self.total_steps - steps) / steps)

    def run_done(self, name: str, ok: bool, seconds: float, note: str) -> None:
        self.finished += 1
        self.failed += not ok
        self.done_steps += self.cost.get(name, 0)
        width = len(str(self.total_runs))
        status = "done  " if ok else "FAILED"
        self.console.print(f"[{self.finished:>{width}}/{self.total_runs}] {status} {name}  "
                           f"{note}  ({_hms(seconds)}; sweep eta {self.eta(self.done_steps)})",
                           markup=False, highlight=False, soft_wrap=True)

    def note(self, text: str) -> None:
        self.console.print(text, markup=False, highlight=False, soft_wrap=True)

    def tick(self, running: list[str]) -> None:
        if self.bar is None:
            return
        steps = self.done_steps + sum(min(self.steps_of(n), self.cost.get(n, 0)) for n in running)
        runs = f"{self.finished}/{self.total_runs} runs" + (f", {self.failed} failed"
                                                            if self.failed else "")
        self.bar.update(self.task, completed=steps, runs=runs, eta=self.eta(steps))

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()
