"""Chaos: a sweep whose workers are SIGKILLed at random moments still gives every run's eval.csv
byte for byte as an undisturbed sweep of the same grid.

Runs the grid once undisturbed, then again while killing a random running worker K times at
random moments (the sweep retries a killed run from its checkpoint; a sweep that gives up is
simply run again, as a user would), and compares.

    python benchmarks/chaos_sweep.py [--kills 10] [--preset quick | --file GRID.toml] [--seed 0]

Last line: RESULT kills=K runs=N identical=M
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

EXE = [sys.executable, "-m", "ermrl.cli"]


def workers_of(pid: int) -> list[int]:
    """The sweep's running `ermrl.studies.worker` children."""
    try:
        kids = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
    except OSError:
        return []
    out = []
    for k in map(int, kids):
        try:
            if b"ermrl.studies.worker" in Path(f"/proc/{k}/cmdline").read_bytes():
                out.append(k)
        except OSError:
            pass
    return out


def chaos(cmd: list[str], kills: int, rng: np.random.Generator, gap: tuple[float, float]) -> int:
    """Run `cmd` until it succeeds, killing a random worker `kills` times; returns kills done."""
    done = 0
    while True:
        proc = subprocess.Popen([*cmd, "--retries", str(kills + 2)], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        while proc.poll() is None:
            time.sleep(rng.uniform(*gap))
            victims = workers_of(proc.pid)
            if done < kills and victims:
                os.kill(int(rng.choice(victims)), signal.SIGKILL)
                done += 1
        if proc.returncode == 0:
            return done


def compare(a: Path, b: Path) -> tuple[int, int]:
    names = sorted(p.name for p in a.iterdir() if (p / "eval.csv").is_file())
    same = sum((a / n / "eval.csv").read_bytes() == (b / n / "eval.csv").read_bytes()
               for n in names)
    return len(names), same


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--kills", type=int, default=10)
    ap.add_argument("--preset", default=None)
    ap.add_argument("--file", type=Path, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--gap", type=float, nargs=2, default=(1.0, 6.0),
                    help="seconds between kills: uniform in [a, b]")
    a = ap.parse_args(argv)
    grid = ["--file", str(a.file)] if a.file else ["--preset", a.preset or "quick"]
    rng = np.random.default_rng(a.seed)
    with tempfile.TemporaryDirectory() as tmp:
        calm, hit = Path(tmp, "undisturbed"), Path(tmp, "killed")
        base = [*EXE, "sweep", *grid, "--workers", str(a.workers)]
        subprocess.run([*base, "--out", str(calm)], check=True, capture_output=True)
        kills = chaos([*base, "--out", str(hit)], a.kills, rng, tuple(a.gap))
        runs, same = compare(calm, hit)
    print(f"RESULT kills={kills} runs={runs} identical={same}")
    return 0 if same == runs and kills == a.kills else 1


if __name__ == "__main__":
    sys.exit(main())
