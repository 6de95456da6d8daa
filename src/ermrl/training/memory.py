"""What a run will hold in memory at its fullest, against the machine's memory, checked before
its folder is written: a replay, network or batch that cannot fit in the machine (or its
container's limit) is refused in one line, not met hours in by a MemoryError or the kernel's OOM
killer. It refuses only what cannot fit in the whole memory: it reserves nothing, so runs side by
side (a sweep's workers) or other programs can still exhaust it together.

The parts, as the code allocates them: the replay's rows that the run can fill (float32 obs,
action and reward, a terminated byte; n-step rows keep their next obs and a discount too), its
arrays written at once (each storage's int64 `end` column; PER's and LAP's sum and min trees,
padded to a power of 32), and two more copies of the filled rows while a checkpoint is written;
eight copies of the parameters (online, target, Adam's two moments, gradients, XLA's
temporaries); a batch's inputs and each layer's activations and gradients; AN2N's dilemma memory
and similarity window; and the interpreter, JAX and MuJoCo (about 0.5 GiB). An estimate: it does
not model XLA's buffers exactly.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path

from ermrl.core.config import RunConfig
from ermrl.core.errors import ConfigError
from ermrl.explore import ExploreSettings, explorer_spec
from ermrl.replay import ReplaySettings, replay_spec, sampler_spec
from ermrl.replay.sumtree import level_sizes
from ermrl.training import kinds

GIB = 2**30
RUNTIME = GIB // 2
HINTS = {"replay": "--buffer-size (ERM: --erm.key-capacity, --erm.non-capacity)",
         "networks": "--hidden-sizes", "batches": "--batch-size or --hidden-sizes",
         "AN2N": "--an2n.dilemma-capacity or --an2n.quantile-window", "runtime": "nothing"}


def _mlp(sizes: list[int]) -> int:
    return sum((a + 1) * b for a, b in itertools.pairwise(sizes))


def _tree(capacity: int) -> int:
    """Bytes of a segment tree's float64 levels."""
    return 8 * sum(level_sizes(capacity))


def estimate(cfg: RunConfig, obs_dim: int, act_dim: int) -> dict[str, int]:
    """Bytes by part, at the run's fullest."""
    row = 4 * (obs_dim + act_dim + 1) + 1 + (4 * obs_dim + 4 if cfg.n_step > 1 else 0)
    settings = ReplaySettings.of(cfg)
    capacities, within = replay_spec(cfg.replay).storages(settings)
    filled = min(sum(capacities), cfg.total_steps) * row
    replay = filled * (3 if cfg.checkpoint_every else 1) + 8 * sum(capacities)
    replay += sampler_spec(within).trees(settings) * sum(_tree(c) for c in capacities)
    spec = kinds.algo(cfg.algo)
    widths, critics = list(cfg.hidden_sizes), spec.critics
    params = (_mlp([obs_dim, *widths, act_dim * spec.actor_outputs])
              + critics * _mlp([obs_dim + act_dim, *widths, 1]))
    parts = {"replay": replay, "networks": params * 4 * 8,
             "batches": cfg.batch_size * (row + 4 * 4 * sum(widths) * (1 + 2 * critics))}
    explorer = explorer_spec(cfg.explore)
    if explorer.memory is not None:
        evals = cfg.total_steps // cfg.eval_every + 1
        parts[explorer.label] = explorer.memory(ExploreSettings.of(cfg), obs_dim, evals,
                                                cfg.total_steps)
    return parts | {"runtime": RUNTIME}


def total_memory() -> int | None:
    """The machine's physical memory, or its cgroup's limit where that is lower (a container);
    None where neither is known."""
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        total = None
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if limit.isdigit() and (total is None or int(limit) < total):
            total = int(limit)
    except OSError:
        pass
    return total


def check(cfg: RunConfig, obs_dim: int, act_dim: int, resume: bool = False,
          memory: int | None = None) -> None:
    parts = estimate(cfg, obs_dim, act_dim)
    memory = total_memory() if memory is None else memory
    if memory is None or sum(parts.values()) <= memory:
        return
    big = max(parts, key=parts.__getitem__)
    shown = ", ".join(f"{k} {v / GIB:.1f}" for k, v in parts.items() if v >= 0.05 * GIB)
    then = ("it cannot continue on this machine: resume it on one with more memory" if resume
            else f"lower {HINTS[big]}")
    raise ConfigError(f"this run would hold about {sum(parts.values()) / GIB:.1f} GiB at its "
                      f"fullest ({shown}), more than this machine's {memory / GIB:.1f} GiB: "
                      f"{then}")


def refuse_memory_error(e: MemoryError) -> ConfigError:
    return ConfigError(f"this run does not fit in memory ({e}); lower --buffer-size, "
                       f"--batch-size, --hidden-sizes or AN2N's capacities")
