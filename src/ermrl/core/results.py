"""The run-folder format: what a run writes and what `report` reads. No JAX here.

    config.json   the resolved RunConfig, package versions and provenance (the code's hash, the
                  git commit in a checkout, the CPU), plus one entry per resume
    eval.csv      step, mean_return, std_return, mean_length, return_0..return_{K-1}
    train.csv     step, episodes, steps_per_sec, losses and diagnostics, every log_every steps
    policy.safetensors   the final actor (see policy.py)
    states/step_<t>.npz  evaluation states and Q values (only with --record-states)
    DONE          written last
    LOCK          who writes the run now, while it does (locks.py)
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from ermrl.core import reading
from ermrl.core.config import SETTINGS_GROUPS, RunConfig, from_dict, to_dict
from ermrl.core.errors import RunDirError
from ermrl.core.folder import Folder
from ermrl.core.locks import LOCK as LOCK  # a run folder's LOCK is part of its format: callers
from ermrl.core.locks import RunLock as RunLock  # name results.LOCK, results.RunLock, results.holder
from ermrl.core.locks import holder as holder
from ermrl.core.provenance import cpu_model, provenance

CONFIG, EVAL, TRAIN, DONE, STATES = "config.json", "eval.csv", "train.csv", "DONE", "states"
CHECKPOINT = "checkpoint.safetensors"  # written by checkpoint.py (JAX); named here for sweeps
MANIFEST = "sweep.json"  # a sweep's expected runs, read by the report
# Fields that say where or how a run is shown, not what it computes: a resume or a rerun sweep
# may change them.
PRESENTATION = ("out", "overwrite", "progress", "tensorboard", "track", "wandb",
                "checkpoint_every", "keep_checkpoint", "cpu")


def comparable(config: dict[str, Any], groups_read: Callable[[RunConfig], frozenset[str]],
               parse: Callable[[dict[str, Any]], RunConfig] = from_dict) -> dict[str, Any]:
    """The fields that decide a run's numbers. A config written before a settings group existed
    gets that group's defaults, which is what it ran with; the groups the run does not read
    (`groups_read`, training.kinds': SAC's for a TD3 run, AN2N's for plain replay) are left
    out. `parse` reads a config dict (one with a plugin's settings group needs its class)."""
    with contextlib.suppress(TypeError, ValueError):  # else compared as written
        cfg = parse(config)
        read = groups_read(cfg)
        config = {k: v for k, v in to_dict(cfg).items() if k not in SETTINGS_GROUPS or k in read}
    return {k: v for k, v in config.items() if k not in PRESENTATION}
PACKAGES = ("ermrl", "jax", "jaxlib", "flax", "optax", "gymnasium", "mujoco", "numpy")


def versions() -> dict[str, str]:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def check_run_dir(path: Path, overwrite: bool) -> None:
    """Refuse a folder that already holds a run (unless overwrite) or holds anything else."""
    if not path.exists():
        return
    if not path.is_dir():
        raise RunDirError(f"--out '{path}' is a file; give a folder for the run")
    if (path / CONFIG).exists():
        if not overwrite:
            raise RunDirError(f"'{path}' already holds a run; pass --overwrite to replace it or "
                              "choose another --out")
    elif any(p.name != LOCK for p in path.iterdir()):
        raise RunDirError(f"--out '{path}' is not empty and holds no ermrl run; choose an empty "
                          "or new folder")


IN_PLACE = (EVAL, TRAIN, LOCK)  # appended to or cut in place, never replaced whole


def check_writable(run_dir: Path) -> None:
    """Before a resume writes anything: no link anywhere in the run folder, and a single name
    on each file written in place (folder.py says why)."""
    if not Path(run_dir).is_dir():
        return  # nothing there to write through: the caller says what is missing
    folder = Folder(run_dir)
    folder.check_tree()
    folder.check_in_place(IN_PLACE)


def create_run_dir(path: Path, overwrite: bool) -> RunLock:
    """Check, lock, then (with overwrite) empty the folder: a run in progress is never deleted."""
    check_run_dir(path, overwrite)
    folder = Folder(path)
    if overwrite and path.is_dir():  # a link anywhere inside refuses the run before it locks
        folder.check_tree()  # or removes anything; the logs go whole, so only the LOCK is
        folder.check_in_place((LOCK,))  # written in place
    folder.make()
    lock = RunLock(path).acquire()
    if overwrite:
        try:
            folder.empty(keep=(LOCK,))
        except BaseException:
            lock.release()
            raise
    return lock


def write_config(run_dir: Path, config: dict[str, Any], name: str, variant: str, obs_dim: int,
                 act_dim: int) -> None:
    info = {"config": config, "name": name, "variant": variant, "versions": versions(),
            "env": {"obs_dim": obs_dim, "act_dim": act_dim}, "provenance": provenance()}
    Folder(run_dir).write_json(CONFIG, info)


def record_resume(run_dir: Path, step: int) -> None:
    """A resume adds the code that continued the run, so that a run begun by one code version
    and finished by another says so."""
    info = read_config(run_dir)
    info.setdefault("resumes", []).append({"step": step, **provenance()})
    Folder(run_dir).write_json(CONFIG, info)


def record_usage(run_dir: Path, segment: int, from_step: int, to_step: int,
                 seconds: float) -> None:
    """What one session of the run cost (config.json's `usage`, entry `segment`: the first
    session is 0, each resume adds one): its steps, wall seconds and the process's peak resident
    memory. Written at each checkpoint and at the end, so a killed session keeps what it had
    reached at its last checkpoint (the steps after it are run again, and counted again)."""
    import resource

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    info = read_config(run_dir)
    usage = info.setdefault("usage", [])
    entry = {"from_step": from_step, "to_step": to_step, "seconds": round(seconds, 1),
             "peak_rss_mib": round(peak, 1), "cpu": cpu_model()}  # not provenance(): no hashing, no git
    usage[segment:] = [entry]
    Folder(run_dir).write_json(CONFIG, info)


def usage_totals(info: dict[str, Any]) -> tuple[float, float]:
    """A run's wall hours (its sessions summed) and peak memory in MiB (its largest session's),
    from config.json's `usage`; NaN for a run made before usage was recorded."""
    usage = [u for u in info.get("usage", []) if isinstance(u, dict)]
    try:
        if usage:
            return (sum(float(u["seconds"]) for u in usage) / 3600,
                    max(float(u["peak_rss_mib"]) for u in usage))
    except (KeyError, TypeError, ValueError):
        pass
    return math.nan, math.nan


def eval_columns(episodes: int) -> list[str]:
    return ["step", "mean_return", "std_return", "mean_length",
            *(f"return_{i}" for i in range(episodes))]


def eval_row(step: int, returns: Any, lengths: list[int]) -> dict[str, Any]:
    row = {"step": step, "mean_return": float(returns.mean()), "std_return": float(returns.std()),
           "mean_length": float(sum(lengths) / len(lengths))}
    row.update({f"return_{i}": float(r) for i, r in enumerate(returns)})
    return row


def mark_done(run_dir: Path) -> None:
    Folder(run_dir).write(DONE, b"done\n")


def is_done(run_dir: Path) -> bool:
    return (run_dir / DONE).is_file()


class CsvLog:
    """Append-only CSV with a fixed header; each row is flushed so a crash loses at most one. A
    value for a column the header lacks is an error, never dropped.

    `truncate_to` (a resume) first cuts the file back to the byte offset a checkpoint recorded,
    so rows written after that checkpoint are written again, never twice. `mark()` is what a
    checkpoint records of the file: its length and the SHA-256 of its bytes, kept as rows are
    written, so that a resume can tell the file is the one the checkpoint saw."""

    def __init__(self, folder: Folder, name: str, columns: list[str],
                 truncate_to: int | None = None) -> None:
        self.columns, self.path = columns, folder / name
        self.file = folder.append(name, truncate_to)
        kept = reading.read_bytes(self.path, reading.CSV_LIMIT) if self.file.tell() else b""
        self.sha, self.size = hashlib.sha256(kept), len(kept)
        self.buf = io.StringIO()
        self.writer = csv.DictWriter(self.buf, columns)
        if self.size == 0:
            self.writer.writeheader()
            self._flush()

    def row(self, values: dict[str, Any]) -> None:
        if unknown := sorted(set(values) - set(self.columns)):
            raise ValueError(f"{self.path.name} has no column for {', '.join(unknown)}: a "
                             "component returned a value it did not declare in train_columns")
        self.writer.writerow({k: _fmt(v) for k, v in values.items()})
        self._flush()

    def _flush(self) -> None:
        text = self.buf.getvalue()
        self.buf.seek(0)
        self.buf.truncate()
        self.file.write(text)
        self.file.flush()
        data = text.encode()
        self.sha.update(data)
        self.size += len(data)

    def mark(self) -> dict[str, Any]:
        """Its length and digest for a checkpoint, once its rows are on disk (fsync): a power
        cut must not leave a checkpoint whose logs are shorter than it says."""
        os.fsync(self.file.fileno())
        return {"bytes": self.size, "sha256": self.sha.hexdigest()}

    def close(self) -> None:
        self.file.close()

    def __enter__(self) -> CsvLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _fmt(v: Any) -> Any:
    return repr(float(v)) if isinstance(v, float) else v


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def read_json(path: Path) -> Any:
    try:
        return json.loads(reading.read_text(Path(path)))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:
        raise RunDirError(f"'{path}' is corrupt ({e}); delete it or restore it") from None


def last_step(run_dir: Path) -> int:
    """The step of the last train.csv row (0 if none): how far a running run has got."""
    path = Path(run_dir) / TRAIN
    try:
        with path.open("rb") as f:
            f.seek(max(0, path.stat().st_size - 4096))
            lines = f.read().decode(errors="replace").strip().splitlines()
        return int(lines[-1].split(",", 1)[0]) if len(lines) > 1 else 0
    except (OSError, ValueError, IndexError):
        return 0


def read_config(run_dir: Path) -> dict[str, Any]:
    path = Path(run_dir) / CONFIG
    if not path.is_file():
        raise RunDirError(f"'{run_dir}' is not an ermrl run folder (no {CONFIG})")
    try:
        info = json.loads(reading.read_text(path))
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:
        raise RunDirError(f"'{path}' is corrupt ({e}); the run cannot be read") from None
    if not isinstance(info, dict) or not isinstance(info.get("config"), dict):
        raise RunDirError(f"'{path}' holds no run config; the run cannot be read")
    return info


def record_states(run_dir: Path, t: int, states: np.ndarray, q: np.ndarray,
                  episodes: list) -> None:
    """states/step_<t>.npz: the evaluation states, Q(s, pi(s)) and each state's episode index."""
    ep_index = np.concatenate([np.full(len(ep.rewards), i) for i, ep in enumerate(episodes)])
    buf = io.BytesIO()
    np.savez(buf, step=np.int64(t), states=states, q=q.astype(np.float32), episode=ep_index)
    Folder(run_dir).sub(STATES).write(f"step_{t}.npz", buf.getvalue())
