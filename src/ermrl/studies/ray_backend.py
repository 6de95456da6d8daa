"""The Ray backend: each run a Ray task that starts the usual worker on a node of the cluster.

A node that sees the sweep's folder (the same machine, or a shared file system: the token file
the driver wrote is readable there) runs the worker on it directly. Any other runs it in a
temporary folder and its files travel: each checkpoint (with config.json, eval.csv and train.csv
as they stood) goes to the `Inbox` actor on the driver's node as soon as it is written, the
driver writes it into the run folder, and the finished run's files come back with the task's
result. A run retried after its node was lost takes the driver's last checkpoint with it, so it
resumes from there on whichever node it lands. No JAX here.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import tempfile
import time
from pathlib import Path
from typing import Any

from ermrl.core import results
from ermrl.core.config import RunConfig, to_dict
from ermrl.core.errors import ConfigError, RunDirError
from ermrl.core.folder import Folder
from ermrl.core.threads import claimed_core
from ermrl.studies.executors import WORK, Done, Outcome, Retry, Tick, outcome, retryable, start_worker

# A checkpoint is resumed with these beside it (and any recorded states); LOCK names a writer
# that is gone by then.
BESIDE = (results.CONFIG, results.EVAL, results.TRAIN)
WATCH_SECONDS = 0.5  # how often a task looks for a new checkpoint: one stat call
RESOURCES = "ERMRL_RAY_RESOURCES"  # JSON: custom resources every run's task asks for
UNSHARED = "ERMRL_RAY_UNSHARED"  # set in a node's environment: it never writes the folder itself
Files = dict[str, bytes]


def checkpoint_files(run_dir: Path, seen: tuple[int, ...] | None = None
                     ) -> tuple[tuple[int, ...], Files] | None:
    """The run's checkpoint and the files it resumes with, with the checkpoint's identity (inode,
    mtime, size: an atomic rename changes them); None if there is none or it is still `seen`.
    The checkpoint is read first: the logs only grow, so they then hold at least the bytes up to
    the offsets it recorded (a resume cuts what follows)."""
    try:
        with (run_dir / results.CHECKPOINT).open("rb") as f:
            st = os.fstat(f.fileno())
            sig = (st.st_ino, st.st_mtime_ns, st.st_size)
            if sig == seen:
                return None
            files = {results.CHECKPOINT: f.read()}
        for name in BESIDE:
            files[name] = (run_dir / name).read_bytes()
        for p in sorted((run_dir / results.STATES).glob("step_*.npz")):  # --record-states: not
            files[f"{results.STATES}/{p.name}"] = p.read_bytes()  # recorded again on a resume
    except FileNotFoundError:  # none yet, or the run just finished and removed it
        return None
    return sig, files


def write_checkpoint(run_dir: Path, files: Files) -> None:
    """A checkpoint received from a node, into the driver's run folder: the logs and config
    first and the checkpoint last, each atomically, so the folder always resumes (a log longer
    than an older checkpoint's offsets is cut back by the resume)."""
    for name in sorted(files, key=lambda n: n == results.CHECKPOINT):
        Folder(run_dir).write(name, files[name])


class Inbox:
    """A Ray actor on the driver's node: the newest checkpoint of each run that tasks on nodes
    without the folder sent, until the driver takes them. One per run: a newer one replaces an
    older one not yet taken. The bytes live in this process (not only in the object store,
    where an object stays on, and is lost with, the node that put it)."""

    def __init__(self) -> None:
        self.latest: dict[str, Files] = {}

    def put(self, name: str, files: Files) -> None:
        self.latest[name] = files

    def take(self) -> dict[str, Files]:
        latest, self.latest = self.latest, {}
        return latest


def _watch(proc: Any, run_dir: Path, name: str, inbox: Any) -> int:
    """Wait for the worker, sending each new checkpoint to the inbox. One send in flight per
    run: a checkpoint is read only once the previous one has arrived, so one written meanwhile
    and already replaced is never sent."""
    import ray

    seen, sending = None, None
    while (rc := proc.poll()) is None:
        time.sleep(WATCH_SECONDS)
        idle = sending is None or ray.wait([sending], timeout=0)[0]
        if idle and (new := checkpoint_files(run_dir, seen)) is not None:
            seen, files = new
            sending = inbox.put.remote(name, files)
    if sending is not None:  # landed before this task's result, which supersedes it
        ray.wait([sending], timeout=60)
    return rc


def ray_task(config: dict[str, Any], name: str, out: str, token: str, inbox: Any = None,
             start: list[Any] | None = None) -> tuple[int, str, Files | None]:
    """One run on a Ray node. `start`: [a reference to the driver's last checkpoint files], which
    a node without the folder fetches and resumes from (a reference in a list is not fetched
    unless asked for, so a node that shares the folder moves no bytes)."""
    t0, shared = time.perf_counter(), Path(out, WORK, "token")
    if not os.environ.get(UNSHARED) and shared.is_file() and shared.read_text() == token:
        with claimed_core() as core:
            proc, log = start_worker(config, name, Folder(Path(out)).sub(WORK), core)
            o = outcome(name, proc.wait(), t0, log, Path(config["out"]))
        return o.code, o.error, None
    with tempfile.TemporaryDirectory() as tmp, claimed_core() as core:
        run_dir = Path(tmp) / name
        if start:
            import ray

            write_checkpoint(run_dir, ray.get(start[0]))  # the worker resumes from it
        proc, log = start_worker({**config, "out": str(run_dir)}, name,
                                 Folder(Path(tmp)).sub(WORK), core)
        rc = proc.wait() if inbox is None else _watch(proc, run_dir, name, inbox)
        o = outcome(name, rc, t0, log, run_dir)
        files = {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*"))
                 if p.is_file() and p.name != results.LOCK and not p.name.startswith(".")
                 } if run_dir.is_dir() else {}
        files[f"../{WORK}/{name}.log"] = log.read_bytes()
        return o.code, o.error, files


def _write_back(out: Path, name: str, files: Files) -> None:
    """A finished task's files over the run folder, DONE last; files the run no longer has (its
    checkpoint) go once DONE is written. Never emptied first: until DONE the folder still
    resumes from the last checkpoint received."""
    run_dir, folder = out / name, Folder(out).sub(name)
    for rel, data in sorted(files.items(), key=lambda kv: kv[0] == results.DONE):
        # the worker's log comes as ../_sweep/<run>.log: it belongs in the sweep's folder
        Folder(out).write(rel[3:], data) if rel.startswith("../") else folder.write(rel, data)
    if results.DONE in files:
        for p in run_dir.iterdir():
            if p.is_file() and p.name not in files and p.name != results.LOCK:
                folder.remove(p.name)
        # A LOCK left by a worker on a lost node that shared the folder: taken and so removed
        # (a fresh one of another host's is left to its lease).
        with contextlib.suppress(RunDirError):
            results.RunLock(folder).acquire().release()


def _collect(ray: Any, ref: Any, out: Path, name: str) -> tuple[int, str]:
    try:
        rc, error, files = ray.get(ref)
    except ray.exceptions.RayError as e:  # the task's worker or its node died
        return -9, f"ray: {str(e).strip().splitlines()[-1]}"
    if files is not None:
        _write_back(out, name, files)
    return rc, error


def task_resources() -> dict[str, float]:
    """$ERMRL_RAY_RESOURCES: custom resources each run's task asks for, e.g. '{"big": 1}' to keep
    runs on nodes started with `--resources '{"big": 4}'`."""
    text = os.environ.get(RESOURCES, "").strip()
    if not text:
        return {}
    try:
        res = json.loads(text)
        if not isinstance(res, dict) or not all(isinstance(v, int | float) and v > 0
                                                for v in res.values()):
            raise ValueError
    except ValueError:
        raise ConfigError(f"{RESOURCES} must be a JSON object of resource names to positive "
                          f"numbers, like '{{\"worker_node\": 1}}'; got {text!r}") from None
    return {str(k): float(v) for k, v in res.items()}


def _inbox(ray: Any) -> Any:
    """The inbox on the driver's own node: it must outlive any worker node."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=False)
    return ray.remote(Inbox).options(num_cpus=0, scheduling_strategy=here).remote()


def _drain(ray: Any, inbox: Any, out: Path, running: set[str]) -> None:
    for name, files in ray.get(inbox.take.remote()).items():
        if name in running:  # a run already collected has its final files written
            write_checkpoint(out / name, files)


def execute_ray(cfgs: list[RunConfig], out: Path, workers: int, address: str | None,
                retries: int, done: Done, retry: Retry, tick: Tick) -> list[Outcome]:
    try:
        import ray
    except ImportError:
        raise ConfigError("--backend ray needs the ray extra: pip install 'ermrl[ray]'") from None
    resources, token = task_resources(), secrets.token_hex(16)
    Folder(out).sub(WORK).write("token", token.encode())
    quiet: dict[str, Any] = {"log_to_driver": False, "logging_level": "ERROR"}
    if address:
        ray.init(address=address, **quiet)
    else:
        ray.init(num_cpus=workers, include_dashboard=False, **quiet)
    # Ray's own retries would start a lost run again with its first arguments, from step 0:
    # ermrl's retry sends the run's latest checkpoint instead.
    extra: dict[str, Any] = {"resources": resources} if resources else {}
    task = ray.remote(num_cpus=1, max_retries=0, **extra)(ray_task)
    inbox = _inbox(ray)

    def submit(c: RunConfig, attempt: int) -> None:
        saved = checkpoint_files(out / c.name)
        start = None if saved is None else [ray.put(saved[1])]
        ref = task.remote(to_dict(c), c.name, str(out.resolve()), token, inbox, start)
        pending[ref] = (c, time.perf_counter(), attempt)

    pending: dict[Any, tuple[RunConfig, float, int]] = {}
    for c in cfgs:
        submit(c, 1)
    outcomes = []
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            # After the wait: a finished task's last send has landed, so its result, written
            # next, supersedes it.
            _drain(ray, inbox, out, {c.name for c, _, _ in pending.values()})
            for ref in ready:
                cfg, t0, attempt = pending.pop(ref)
                rc, error = _collect(ray, ref, out, cfg.name)
                o = Outcome(cfg.name, rc == 0, time.perf_counter() - t0, error,
                            str(out / WORK / f"{cfg.name}.log"), attempt, rc)
                if not o.ok and retryable(rc) and attempt <= retries:
                    retry(o)
                    submit(cfg, attempt + 1)
                    continue
                outcomes.append(o)
                done(o)
            tick([c for c, _, _ in pending.values()])
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        ray.shutdown()
    return outcomes
