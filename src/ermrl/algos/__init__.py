"""The algorithms, each declared once by its `SPEC` (spec.py): name -> AlgoSpec."""

from __future__ import annotations

from ermrl.algos import ddpg, sac, td3
from ermrl.algos.common import Agent, LearnerSettings
from ermrl.algos.spec import AlgoSpec

ALGOS: dict[str, AlgoSpec] = {s.name: s for s in (ddpg.SPEC, td3.SPEC, sac.SPEC)}

__all__ = ["ALGOS", "Agent", "AlgoSpec", "LearnerSettings"]
