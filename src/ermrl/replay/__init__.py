"""Replay: storage (ring arrays) x sampler x mixing (one buffer, ERM's key/non-key pair, or the
newest transition appended). A sampler is a rank function (uniform, linear) or a stateful
`Sampler` (PER and LAP: `PrioritySampler`; ERE: `RecentSampler`), under one `SingleReplay` or
under each of ERM's two buffers (`erm.within_buffer`: uniform, linear, per, lap). Each kind is
declared once in kinds.py (spec.py: what a declaration holds); `make_replay`
builds from the settings groups (`ReplaySettings`), not a whole RunConfig; with n_step > 1 any
of them is fed n-step transitions (`NStepReplay`, nstep.py).

Every replay has `add(Transition)`, `sample(n, rng, progress) -> Sample`, `update_priorities(
slots, td_abs)` (a no-op unless `prioritized`), `state()`/`restore()` and `len()`.
"""

from __future__ import annotations

from ermrl.core.types import Replay, Transition
from ermrl.replay.dual import DualReplay, key_count, key_fraction
from ermrl.replay.kinds import REPLAYS, SAMPLERS, erm_replay, replay_spec, sampler, sampler_spec
from ermrl.replay.nstep import NStep, NStepReplay
from ermrl.replay.prioritized import (
    PrioritySampler,
    annealed_beta,
    lap_priority,
    per_priority,
    prioritized_replay,
)
from ermrl.replay.recent import CombinedReplay, RecentSampler, ere_replay, ere_window
from ermrl.replay.samplers import RankFn, RankSampler, Sampler, linear, uniform
from ermrl.replay.single import SingleReplay
from ermrl.replay.spec import ReplaySettings, ReplaySpec, SamplerSpec
from ermrl.replay.storage import Storage


def make_replay(kind: str, obs_dim: int, act_dim: int, s: ReplaySettings | None = None) -> Replay:
    """The replay that `kind` (RunConfig.replay) names, from its settings groups (default:
    every group's defaults), fed n-step transitions when s.n_step > 1."""
    s = ReplaySettings() if s is None else s
    replay = replay_spec(kind).make(obs_dim, act_dim, s)
    return replay if s.n_step == 1 else NStepReplay(replay, s.n_step, s.gamma)


__all__ = [
    "REPLAYS",
    "SAMPLERS",
    "CombinedReplay",
    "DualReplay",
    "NStep",
    "NStepReplay",
    "PrioritySampler",
    "RankFn",
    "RankSampler",
    "RecentSampler",
    "Replay",
    "ReplaySettings",
    "ReplaySpec",
    "Sampler",
    "SamplerSpec",
    "SingleReplay",
    "Storage",
    "Transition",
    "annealed_beta",
    "ere_replay",
    "ere_window",
    "erm_replay",
    "key_count",
    "key_fraction",
    "lap_priority",
    "linear",
    "make_replay",
    "per_priority",
    "prioritized_replay",
    "replay_spec",
    "sampler",
    "sampler_spec",
    "uniform",
]
