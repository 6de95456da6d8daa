"""Weights & Biases beside the run folder's CSV logs (`--track wandb`, the 'wandb' extra).

What it logs: the resolved config; every train.csv and eval.csv row under the same column
names, as `train/<column>` and `eval/<column>` at the row's env step (AN2N's and ERM's
diagnostics are train.csv columns); a sweep's runs grouped by their grid (`--wandb.group`) and
by algorithm and variant (the job type).

A resumed run continues the same W&B run: its id is kept in the run folder (`wandb.json`), and
used again when the same user logs to the same entity and project as before. Otherwise (a
folder someone sent you, another project) a new W&B run starts under the same name, its config
noting the id it continues, so nobody's run is logged into from a copy of their folder.

No step twice, none lost. W&B writes (offline) or uploads (online) what it is sent from a
buffer of its own, some time after it is sent, so a SIGKILL loses the rows still in that
buffer. The last step of each section is recorded beside the id when W&B has finished a
session, and the record says whether a session is open. A resume then knows what W&B holds:
after a finished session, everything up to the recorded steps; after a killed one, what W&B
itself says it holds (online, the resumed run's step, below which W&B ignores a row; offline,
the last step of each section in the killed sessions' own logs, wandb_log.py). It sends first
the rows of train.csv and eval.csv after those steps, as the checkpoint left them, then
training's.

Tracking never changes or stops training: a missing package, a failing init or a failing log
is one line on stderr, and the run goes on without W&B. WANDB_MODE=offline works as W&B's
own (the tests run only offline).
"""

from __future__ import annotations

import getpass
import json
import re
import sys
from pathlib import Path
from typing import Any

from ermrl.core import reading
from ermrl.core.config import RunConfig, kind_name, to_dict
from ermrl.core.errors import RunDirError
from ermrl.core.folder import Folder
from ermrl.core.results import EVAL, TRAIN, read_csv
from ermrl.training.wandb_log import last_steps

RECORD = "wandb.json"
RUN_ID = re.compile(r"[a-z0-9]{1,64}")


def _say(what: str) -> None:
    print(f"ermrl: W&B tracking {what}; training goes on without it", file=sys.stderr)


def recorded(run_dir: Path) -> dict[str, Any] | None:
    """What an earlier session of this run recorded (id, entity, project, last steps sent); None
    where nothing was, or where the file is not what ermrl writes (a folder may be anyone's)."""
    path = Path(run_dir) / RECORD
    if reading.regular_size(path) is None:
        return None
    try:
        got = json.loads(reading.read_text(path))
    except (RunDirError, ValueError, UnicodeDecodeError, RecursionError):
        got = None
    ok = (isinstance(got, dict) and isinstance(got.get("id"), str)
          and RUN_ID.fullmatch(got["id"]) is not None
          and all(isinstance(got.get(k), str) for k in ("entity", "project", "user"))
          and isinstance(got.get("open"), bool)
          and isinstance(got.get("logged"), dict)
          and all(isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool)
                  for k, v in got["logged"].items()))
    if not ok:
        print(f"ermrl: '{path}' is not what ermrl writes there: a new W&B run is started",
              file=sys.stderr)
        return None
    return got


class WandB:
    """One run's W&B run; `log` and `close` as tracking.TensorBoard's."""

    def __init__(self, cfg: RunConfig, run_dir: Path, wandb: Any) -> None:
        self.folder = Folder(run_dir)
        c = cfg.wandb
        entity, user = c.entity or _default_entity(wandb), getpass.getuser()
        before = recorded(run_dir)
        same = before is not None and (before["entity"], before["project"], before["user"]) == (
            entity, c.project, user)
        config = to_dict(cfg)
        if before is not None and not same:
            config["continues_wandb_run"] = before["id"]  # linked by name and by this note
        self.run = wandb.init(
            project=c.project, entity=c.entity, group=c.group, name=cfg.name,
            job_type=f"{kind_name(cfg.algo)}-{cfg.variant}", tags=[cfg.env], config=config,
            id=before["id"] if same and before else None, resume="allow" if same else None,
            settings=wandb.Settings(silent=True, console="off"))
        self.record = {"id": self.run.id, "entity": entity, "project": c.project, "user": user}
        self.logged: dict[str, int] = {}
        if same and before is not None:
            self.logged = self._held(before) if before["open"] else dict(before["logged"])
        self.sent = dict(self.logged)
        self._write(open_=True)
        self._send_logged_rows(Path(run_dir))

    def _held(self, before: dict[str, Any]) -> dict[str, int]:
        """What W&B holds of a run whose last session was killed."""
        if self.run.settings.mode != "offline":  # W&B ignores a row below the resumed step
            last = max(int(self.run.step) - 1, *before["logged"].values(), -1)
            return {"train": last, "eval": last}
        here = Path(self.run.settings.sync_dir)
        logs = [p for p in here.parent.glob(f"offline-run-*-{before['id']}/run-*.wandb")
                if p.parent != here]
        return {**before["logged"], **last_steps(logs)}

    def _write(self, open_: bool) -> None:
        self.folder.write_json(RECORD, {**self.record, "logged": self.logged, "open": open_})

    def _send_logged_rows(self, run_dir: Path) -> None:
        """The logs' rows W&B does not hold (see above), in step order."""
        rows = [(int(r["step"]), section, r) for section, name in (("eval", EVAL), ("train", TRAIN))
                if (run_dir / name).is_file()
                for r in read_csv(run_dir / name) if int(r["step"]) > self.sent.get(section, -1)]
        for step, section, row in sorted(rows, key=lambda x: (x[0], x[1])):
            self.log(section, {k: _number(v) for k, v in row.items()}, step)

    def log(self, section: str, row: dict[str, Any], step: int) -> None:
        if step <= self.sent.get(section, -1):
            return  # W&B holds it already
        self.run.log({f"{section}/{k}": v for k, v in row.items() if k != "step"
                      and isinstance(v, float | int) and not isinstance(v, bool)}, step=step)
        self.sent[section] = step

    def close(self) -> None:
        self.run.finish()  # W&B writes (offline) or uploads (online) what it holds
        self.logged = dict(self.sent)
        self._write(open_=False)


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _default_entity(wandb: Any) -> str:
    """The entity a run goes to when none is named: the logged-in user's default online, none
    offline (an offline run's entity is the one that syncs it)."""
    if wandb.setup().settings.mode in ("offline", "disabled"):
        return ""
    return str(wandb.Api().default_entity or "")


class Guarded:
    """A tracker whose every failure is one line and the end of tracking, never of training."""

    def __init__(self, cfg: RunConfig, run_dir: Path) -> None:
        self.inner: WandB | None = None
        try:
            import wandb
        except ImportError:
            _say("needs the wandb extra (pip install 'ermrl[wandb]')")
            return
        self._guard("could not start", lambda: setattr(self, "inner", WandB(cfg, run_dir, wandb)))

    def _guard(self, what: str, call: Any) -> None:
        try:
            call()
        except Exception as e:  # W&B's, the network's or the folder's: tracking stops
            _say(f"{what} ({type(e).__name__}: {str(e)[:160]})")
            self.inner = None

    def log(self, section: str, row: dict[str, Any], step: int) -> None:
        if (inner := self.inner) is not None:
            self._guard("stopped", lambda: inner.log(section, row, step))

    def close(self) -> None:
        if (inner := self.inner) is not None:
            self._guard("could not finish", inner.close)
