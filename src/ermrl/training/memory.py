"""What a run will hold in memory at its fullest, against what the machine has available, checked
before its folder is written: a replay, network or batch too large for the machine is refused in
one line at the start, not met hours in by a MemoryError or the kernel's OOM killer (numpy's
zeroed buffers cost nothing until they fill, so nothing fails at allocation).

An estimate, on the generous side: float32 rows of obs, next obs, action and four scalars (the
storage keeps a next obs only at episode ends, the 1-step layout's rows are smaller); eight
copies of the parameters (online, target, Adam's two moments, gradients, XLA's temporaries); and
each layer's activations and their gradients for a batch.
"""

from __future__ import annotations

import itertools
import os

from ermrl.core.config import RunConfig
from ermrl.core.errors import ConfigError

GIB = 2**30
HINTS = {"replay": "--buffer-size (ERM: --erm.key-capacity, --erm.non-capacity)",
         "networks": "--hidden-sizes", "batches": "--batch-size or --hidden-sizes",
         "AN2N": "--an2n.dilemma-capacity or --an2n.quantile-window"}


def _mlp(sizes: list[int]) -> int:
    return sum((a + 1) * b for a, b in itertools.pairwise(sizes))


def estimate(cfg: RunConfig, obs_dim: int, act_dim: int) -> dict[str, int]:
    """Bytes by part, at the run's fullest (a buffer holds at most total_steps rows)."""
    row = 4 * (2 * obs_dim + act_dim + 4)
    if cfg.replay == "erm":
        e = cfg.erm
        capacity = e.key_capacity + e.non_capacity if e.two_buffers else e.non_capacity
    else:
        capacity = cfg.buffer_size
    parts = {"replay": min(capacity, cfg.total_steps) * row}
    if (cfg.replay in ("per", "lap") or (cfg.replay == "cer" and cfg.cer.base == "per")
            or (cfg.replay == "erm" and cfg.erm.within_buffer in ("per", "lap"))):
        parts["replay"] += capacity * 8 * 2  # the sum and min trees are written at once
    widths, critics = list(cfg.hidden_sizes), 1 if cfg.algo == "ddpg" else 2
    params = (_mlp([obs_dim, *widths, act_dim * (2 if cfg.algo == "sac" else 1)])
              + critics * _mlp([obs_dim + act_dim, *widths, 1]))
    parts["networks"] = params * 4 * 8
    parts["batches"] = cfg.batch_size * (row + 4 * 4 * sum(widths) * (1 + 2 * critics))
    if cfg.explore == "an2n":
        a, evals = cfg.an2n, cfg.total_steps // cfg.eval_every + 1
        parts["AN2N"] = (min(a.dilemma_capacity, a.k_dilemma * evals) * obs_dim * 4
                         + min(a.quantile_window, cfg.total_steps) * 8)
    return parts


def available() -> int | None:
    """MemAvailable (Linux), else the free physical pages; None where neither is known."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check(cfg: RunConfig, obs_dim: int, act_dim: int, free: int | None = None) -> None:
    parts = estimate(cfg, obs_dim, act_dim)
    free = available() if free is None else free
    if free is None or sum(parts.values()) <= free:
        return
    big = max(parts, key=parts.__getitem__)
    shown = ", ".join(f"{k} {v / GIB:.1f}" for k, v in parts.items() if v >= 0.05 * GIB)
    raise ConfigError(f"this run would hold about {sum(parts.values()) / GIB:.1f} GiB at its "
                      f"fullest ({shown}), more than the {free / GIB:.1f} GiB this machine has "
                      f"available: lower {HINTS[big]}")


def refuse_memory_error(e: MemoryError) -> ConfigError:
    return ConfigError(f"this run does not fit in memory ({e}); lower --buffer-size, "
                       f"--batch-size, --hidden-sizes or AN2N's capacities")
