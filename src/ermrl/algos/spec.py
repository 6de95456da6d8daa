"""What the rest of ermrl knows of an algorithm, declared once beside it (`SPEC` at the end of
ddpg.py, td3.py, sac.py; `algos.ALGOS` gathers them; an algorithm of your own declares one in
your package, docs/extending.md): how to build it, the settings group it reads, and the sizes
the memory check and the policy export need. Nothing else names an algorithm."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ermrl.algos.common import Agent, LearnerSettings


@dataclass(frozen=True)
class AlgoSpec:
    name: str
    """What --algo, grids, folder names and reports call it."""
    make: Callable[[LearnerSettings, int, int], Agent]
    """(settings, obs_dim, act_dim) -> the Agent."""
    group: str | None = None
    """Its settings group on RunConfig (--td3.*, --sac.*), which a resume and a sweep's skip
    compare; None where it has none. An algorithm of your own names its own group here (its
    `name`) and gives its dataclass as `settings`, or reads a built-in one ("sac")."""
    settings: type | None = None
    """The dataclass of a settings group of its own (`--NAME.*`; the built-ins' groups are
    RunConfig's fields): its value reaches `make` as `LearnerSettings.groups[NAME]`."""
    critics: int = 2
    """Critic networks (twin critics count two): the memory check's parameter count."""
    actor_outputs: int = 1
    """Actor outputs per action dimension: 2 for a Gaussian head (mean first, then log std, as
    SAC's), whose exported policy acts with tanh of the mean."""

    @property
    def label(self) -> str:
        return self.name.upper()
