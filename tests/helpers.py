"""Shared helpers for the integration tests: tiny, fast configs on real envs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from ermrl.core.config import RunConfig

TINY = dict(hidden_sizes=(16, 16), warmup_steps=200, eval_every=300, eval_episodes=2,
            log_every=100, progress=False)


def tiny(out: Path, **kw) -> RunConfig:
    return RunConfig(**{**TINY, "out": out, **kw})


def ermrl(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run the installed console script as a user would."""
    exe = Path(sys.executable).with_name("ermrl")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, cwd=cwd,
                          env={**os.environ}, timeout=600)


def snapshot(path: Path) -> dict[str, bytes]:
    """Every file under path with its bytes (to show nothing was written or changed)."""
    if not path.exists():
        return {}
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*"))
            if p.is_file()}


def without_speed(path: Path) -> list[list[str]]:
    """A train.csv's rows less steps_per_sec, the one column a machine's speed moves."""
    rows = [line.split(",") for line in path.read_text().splitlines()]
    col = rows[0].index("steps_per_sec")
    return [r[:col] + r[col + 1:] for r in rows]
