"""ermrl: DDPG, TD3 and SAC with ERM replay and AN2N exploration, in JAX.

The package imports nothing heavy at import time; `train` and `load_policy` import on first use.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

__version__ = "0.2.0"  # pyproject.toml reads it; CHANGELOG.md says what changed

from ermrl.core.config import RunConfig  # stdlib only: the settings are cheap to import

if TYPE_CHECKING:
    from ermrl.training.policy import NumpyPolicy


def train(config: RunConfig) -> Path:
    """Train one run and return its run folder (see `ermrl.core.config.RunConfig`). Before JAX's
    first import this also sets BLAS and Eigen to one thread, unless XLA_FLAGS or *_NUM_THREADS
    say otherwise (ermrl.core.threads), and turns on JAX's compilation cache (ermrl.core.jitcache);
    `config.cpu` holds the run to one core."""
    from ermrl.core.jitcache import compile_cache_defaults
    from ermrl.core.threads import single_thread_defaults

    single_thread_defaults()
    compile_cache_defaults()
    from ermrl.training.loop import run

    return run(config)


def load_policy(run_dir: str | Path) -> NumpyPolicy:
    """Load a trained policy as a numpy-only callable obs -> action (in the env's units)."""
    from ermrl.training.policy import NumpyPolicy

    return NumpyPolicy.load(Path(run_dir))


__all__ = ["RunConfig", "__version__", "load_policy", "train"]
