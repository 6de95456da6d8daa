"""ERM, AN2N and the replay baselines for Stable-Baselines3 and sbx (`pip install ermrl[sb3]`).

    from ermrl.sb3 import ERMTD3
    model = ERMTD3("MlpPolicy", "Hopper-v5")
    model.learn(100_000)

The buffers go to any SB3/sbx off-policy algorithm through `replay_buffer_class=`; the algorithm
classes add what a scheme needs of the learner (docs/sb3.md).
"""

from __future__ import annotations

try:
    import stable_baselines3  # noqa: F401
    import torch  # noqa: F401
except ImportError as e:  # pragma: no cover - the extra is missing
    raise ImportError(f"ermrl.sb3 needs the sb3 extra: pip install 'ermrl[sb3]' ({e})") from None

from ermrl.sb3.an2n import ERMDDPG, ERMSAC, ERMTD3
from ermrl.sb3.buffers import (
    BUFFERS,
    CERReplayBuffer,
    EREReplayBuffer,
    ERMReplayBuffer,
    ErmrlReplayBuffer,
    LAPReplayBuffer,
    LinearReplayBuffer,
    PrioritizedReplayBuffer,
    SamplerReplayBuffer,
)
from ermrl.sb3.prioritized import PERDDPG, PERSAC, PERTD3

__all__ = ["BUFFERS", "ERMDDPG", "ERMSAC", "ERMTD3", "PERDDPG", "PERSAC", "PERTD3",
           "CERReplayBuffer", "EREReplayBuffer", "ERMReplayBuffer", "ErmrlReplayBuffer",
           "LAPReplayBuffer", "LinearReplayBuffer", "PrioritizedReplayBuffer", "SamplerReplayBuffer"]
