"""Node loss: a Ray sweep whose worker node does not share the sweep's folder loses that node
mid-run, K times, and still gives every run's eval.csv byte for byte as an undisturbed local
sweep, the lost runs resumed from the checkpoints that had travelled to the driver.

    python benchmarks/ray_node_loss.py [--kills 2] [--seeds 0 1 2 3] [--steps 6000] [--every 500]

A real cluster on this machine: a head (1 CPU, resource "head"; the sweep's driver and its
inbox live there) and one worker node at a time (2 CPUs, resource "worker_node", started with
ERMRL_RAY_UNSHARED=1 so that it treats the sweep's folder as unseen, as a node without the
shared file system would). The sweep's tasks ask for "worker_node" (ERMRL_RAY_RESOURCES), so
they run there only. Once a run on the current node has written a checkpoint, the node's ermrl
workers are frozen (SIGSTOP) until that checkpoint has reached the driver, and then the node is
SIGKILLed whole (raylet, agents, Ray workers and the ermrl workers they started) and a fresh one
started in its place.

Last line: RESULT nodes_killed=K runs=N identical=M resumed=R
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RAY = str(Path(sys.executable).with_name("ray"))
EXE = [sys.executable, "-m", "ermrl.cli"]
# The head marks a node dead after 3 missed health checks 0.5 s apart (Ray's default is
# several seconds each): the lost runs fail, and are retried, in seconds.
FAST_DEATH = {"RAY_health_check_period_ms": "500", "RAY_health_check_timeout_ms": "500",
              "RAY_health_check_failure_threshold": "3", "RAY_USAGE_STATS_ENABLED": "0"}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def session(sid: int) -> list[int]:
    """The live processes of session `sid` (zombies are already dead)."""
    pids = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
                if os.getsid(int(d)) == sid and stat.rsplit(")", 1)[1].split()[0] != "Z":
                    pids.append(int(d))
            except OSError:
                pass
    return pids


class Cluster:
    """A Ray head and worker nodes on this machine, each `ray start` in a session of its own: a
    node's processes (raylet, agents, the Ray workers and the ermrl workers they start) are
    exactly that session's, so a node is killed, and the cluster stopped, by session. Never
    `ray stop`: in this Ray it stops every Ray process on the machine, other users' too."""

    def __init__(self, root: Path) -> None:
        self.root, self.port, self.sessions, self.nodes = root, free_port(), [], 0
        self.address = f"127.0.0.1:{self.port}"

    def _start(self, name: str, args: list[str], env: dict[str, str]) -> int:
        cmd = [RAY, "start", "--temp-dir", str(self.root / name), "--disable-usage-stats", *args]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                env={**os.environ, **env}, start_new_session=True)
        self.sessions.append(proc.pid)  # before it can fail: its processes are stopped anyway
        log, _ = proc.communicate(timeout=180)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{log[-2000:]}")
        return proc.pid

    def start_head(self) -> None:
        self._start("head", ["--head", "--port", str(self.port), "--num-cpus", "1",
                             "--resources", '{"head": 1}', "--include-dashboard", "false",
                             "--dashboard-port", str(free_port()),
                             "--ray-client-server-port", str(free_port())], FAST_DEATH)

    def add_node(self, shared: bool = False) -> int:
        """A worker node; `shared`: it writes the sweep's folder itself (this machine's disk
        standing for a shared file system), else it treats the folder as unseen."""
        self.nodes += 1
        tmp = self.node_tmp()  # its runs' temporary folders, which a kill leaves behind:
        tmp.mkdir(parents=True)  # removed with the cluster's folder
        return self._start(f"node{self.nodes}", [
            "--address", self.address, "--num-cpus", "2", "--resources", '{"worker_node": 2}'],
            {"TMPDIR": str(tmp), **({} if shared else {"ERMRL_RAY_UNSHARED": "1"})})

    def node_tmp(self) -> Path:
        return self.root / f"node{self.nodes}-tmp"

    def freeze(self, sid: int) -> None:
        """SIGSTOP the node's ermrl workers: its runs go no further, and its Ray tasks go on."""
        for pid in session(sid):
            with contextlib.suppress(OSError):
                if b"ermrl.studies.worker" in Path(f"/proc/{pid}/cmdline").read_bytes():
                    os.kill(pid, signal.SIGSTOP)

    def kill(self, sid: int) -> None:
        for _ in range(50):  # a raylet may start a worker between the listing and its kill
            if not (pids := session(sid)):
                return
            for pid in pids:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
            time.sleep(0.1)
        raise RuntimeError(f"session {sid} still has processes: {session(sid)}")

    def stop(self) -> None:
        for sid in reversed(self.sessions):
            self.kill(sid)

    def __enter__(self) -> Cluster:
        try:
            self.start_head()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def unfinished(out: Path) -> list[str]:
    grid = json.loads((out / "sweep.json").read_text()) if (out / "sweep.json").is_file() else {}
    return [n for n in grid.get("runs", []) if not (out / n / "DONE").exists()]


def arrived(out: Path, since: float) -> list[str]:
    """Unfinished runs whose driver-side folder got a checkpoint after `since`."""
    return sorted(d.name for d in out.iterdir() if not (d / "DONE").exists()
                  and (d / "checkpoint.safetensors").is_file()
                  and (d / "checkpoint.safetensors").stat().st_mtime > since) if out.is_dir() else []


def written(out: Path, node_tmp: Path, since: float) -> bool:
    """Whether a run wrote a checkpoint after `since`: in the sweep's folder or, on a node that
    does not see it, in that node's temporary run folders."""
    return any(p.stat().st_mtime > since for p in [*out.glob("*/checkpoint.safetensors"),
                                                    *node_tmp.glob("*/*/checkpoint.safetensors")])


def node_loss(cluster: Cluster, grid: Path, out: Path, shares: list[bool], timeout: float = 900
              ) -> tuple[list[dict[str, tuple[int, int]]], int, str]:
    """A Ray sweep of `grid` into `out` on one worker node after another, `shares` saying whether
    each sees the folder. Each but the last is lost mid-run: once one of its runs has written a
    checkpoint, its ermrl workers are frozen (SIGSTOP, so that no run can finish in the meantime,
    however fast the machine), and once that checkpoint is on the driver the node is SIGKILLed
    whole. Returns, for each kill, checkpoint_steps (each unfinished run's checkpoint on the
    driver), the sweep's exit code and its output."""
    node, since, held, frozen = cluster.add_node(shares[0]), time.time(), [], False
    env = {**os.environ, "ERMRL_RAY_RESOURCES": '{"worker_node": 1}'}
    log = out.with_name(out.name + ".log")
    with log.open("w") as f:
        sweep = subprocess.Popen([*EXE, "sweep", "--file", str(grid), "--out", str(out),
                                  "--backend", "ray", "--address", cluster.address,
                                  "--retries", str(len(shares) + 1)], stdout=f,
                                 stderr=subprocess.STDOUT, env=env)
    t0 = time.time()
    try:
        while sweep.poll() is None:
            if time.time() - t0 > timeout:
                raise TimeoutError(f"the sweep ran past {timeout} s:\n{log.read_text()[-3000:]}")
            time.sleep(0.2)
            if len(held) == len(shares) - 1:
                continue
            frozen = frozen or written(out, cluster.node_tmp(), since)
            if frozen:
                cluster.freeze(node)  # again each time: a run may have started since
                if arrived(out, since):
                    held.append(checkpoint_steps(out))
                    cluster.kill(node)
                    node, since, frozen = cluster.add_node(shares[len(held)]), time.time(), False
    finally:
        if sweep.poll() is None:
            sweep.kill()
        sweep.wait()
    return held, sweep.returncode, log.read_text()


def checkpoint_steps(out: Path) -> dict[str, tuple[int, int]]:
    """Each unfinished run's checkpoint step on the driver, and how many resumes its config.json
    then lists: the run's next resume is that one, from this checkpoint or a later one. The step
    is read first: a checkpoint landing in between (the config first, the checkpoint last) can
    only raise the count, never pair a newer step with an older one."""
    from ermrl.training.checkpoint import saved_step

    # A run whose folder the driver is finishing just now ("?": its checkpoint already gone)
    # is done, not held.
    steps = {name: step for name in arrived(out, 0) if (step := saved_step(out / name)) != "?"}
    return {name: (int(step), len(resumes(out / name))) for name, step in steps.items()}


def resumes(run_dir: Path) -> list[int]:
    return [r["step"] for r in json.loads((run_dir / "config.json").read_text()).get("resumes", [])]


def compare(a: Path, b: Path) -> tuple[int, int]:
    names = sorted(p.name for p in a.iterdir() if (p / "eval.csv").is_file())
    same = sum((a / n / "eval.csv").read_bytes() == (b / n / "eval.csv").read_bytes()
               for n in names)
    return len(names), same


def write_grid(path: Path, seeds: list[int], steps: int, every: int) -> Path:
    path.write_text(f'algos = ["td3"]\nvariants = ["base"]\nenvs = ["Pendulum-v1"]\n'
                    f"seeds = {seeds}\n[overrides]\ntotal_steps = {steps}\nwarmup_steps = 200\n"
                    f"eval_every = {every}\neval_episodes = 2\nhidden_sizes = [32, 32]\n"
                    f"checkpoint_every = {every}\nlog_every = 100\n")
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kills", type=int, default=2)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--every", type=int, default=500, help="checkpoint and eval interval")
    ap.add_argument("--alternate", action="store_true",
                    help="every second node sees the folder (a shared file system)")
    a = ap.parse_args(argv)
    # /tmp, not a deep temp folder: Ray's socket paths must stay under 108 characters
    with tempfile.TemporaryDirectory(prefix="ermrl-ray-", dir="/tmp") as tmp:
        grid = write_grid(Path(tmp, "grid.toml"), a.seeds, a.steps, a.every)
        calm, hit = Path(tmp, "undisturbed"), Path(tmp, "lost")
        subprocess.run([*EXE, "sweep", "--file", str(grid), "--out", str(calm), "--workers", "2"],
                       check=True, capture_output=True)
        with Cluster(Path(tmp, "ray")) as cluster:
            shares = [a.alternate and k % 2 == 1 for k in range(a.kills + 1)]
            held, rc, log = node_loss(cluster, grid, hit, shares)
        runs, same = compare(calm, hit)
        resumed = sum(bool(resumes(d)) for d in hit.iterdir() if (d / "config.json").is_file())
    if rc != 0:
        print(log[-3000:])
    print(f"RESULT nodes_killed={len(held)} runs={runs} identical={same} resumed={resumed}")
    return 0 if rc == 0 and same == runs == len(a.seeds) and len(held) == a.kills else 1


if __name__ == "__main__":
    sys.exit(main())
