"""The built-in samplers and replay kinds, each declared once (spec.py says what a declaration
holds): `SAMPLERS` by the name --erm.within-buffer and --cer.base take, `REPLAYS` by --replay's."""

from __future__ import annotations

from ermrl.core.config import RunConfig
from ermrl.core.errors import ConfigError
from ermrl.core.types import Replay
from ermrl.replay.dual import DualReplay
from ermrl.replay.prioritized import PrioritySampler, annealed_beta, lap_priority, per_priority
from ermrl.replay.recent import CombinedReplay, EpisodicUpdates, ere_replay
from ermrl.replay.samplers import RankFn, Sampler, linear, uniform
from ermrl.replay.single import SingleReplay
from ermrl.replay.spec import ReplaySettings, ReplaySpec, SamplerSpec
from ermrl.replay.storage import Storage


def _per(capacity: int, s: ReplaySettings) -> PrioritySampler:
    p = s.per
    return PrioritySampler(capacity, per_priority(p.alpha, p.eps),
                           annealed_beta(p.beta0, p.beta_end, s.warmup_fraction), p.weight_norm)


def _lap(capacity: int, s: ReplaySettings) -> PrioritySampler:
    return PrioritySampler(capacity, lap_priority(s.lap.alpha, s.lap.min_priority))


SAMPLERS: dict[str, SamplerSpec] = {spec.name: spec for spec in (
    SamplerSpec("uniform", lambda n, s: uniform),
    SamplerSpec("linear", lambda n, s: linear),
    # a sum tree, and a min tree where the weights are normalised by the buffer's maximum
    SamplerSpec("per", _per, frozenset({"per"}),
                trees=lambda s: 2 if s.per.weight_norm == "buffer" else 1, prioritized=True),
    SamplerSpec("lap", _lap, frozenset({"lap"}), loss="huber", trees=lambda s: 1,
                prioritized=True),
)}


def sampler_spec(name: str) -> SamplerSpec:
    if name not in SAMPLERS:
        raise ConfigError(f"no sampler '{name}'; the samplers are {', '.join(SAMPLERS)}")
    return SAMPLERS[name]


def sampler(name: str, capacity: int, s: ReplaySettings) -> Sampler | RankFn:
    """A buffer's sampler, fresh for every buffer that asks."""
    return sampler_spec(name).make(capacity, s)


def erm_replay(obs_dim: int, act_dim: int, s: ReplaySettings,
               cap: int | None = None) -> SingleReplay | DualReplay:
    """ERM's key and non-key buffers (at most `cap` rows each), each with `within_buffer`'s
    sampler; one buffer when `two_buffers` is off."""
    c = s.erm
    key_n, non_n = (min(cap, c.key_capacity), min(cap, c.non_capacity)) if cap else (
        c.key_capacity, c.non_capacity)
    if not c.two_buffers:  # ablation: AN2N exploration, one buffer
        return SingleReplay(Storage(non_n, obs_dim, act_dim), sampler(c.within_buffer, non_n, s))
    return DualReplay(Storage(key_n, obs_dim, act_dim), Storage(non_n, obs_dim, act_dim),
                      (sampler(c.within_buffer, key_n, s), sampler(c.within_buffer, non_n, s)), c)


def _erm_storages(s: ReplaySettings) -> tuple[list[int], str]:
    e = s.erm
    return ([e.key_capacity, e.non_capacity] if e.two_buffers else [e.non_capacity],
            e.within_buffer)


def single_buffer(name: str) -> ReplaySpec:
    """One buffer over the sampler of the same name."""
    return ReplaySpec(
        name, lambda o, a, s: SingleReplay(Storage(s.buffer_size, o, a),
                                           sampler(name, s.buffer_size, s)),
        lambda s: ([s.buffer_size], name))


def _cer(obs_dim: int, act_dim: int, s: ReplaySettings) -> Replay:
    base = SingleReplay(Storage(s.buffer_size, obs_dim, act_dim),
                        sampler(s.cer.base, s.buffer_size, s))
    return CombinedReplay(base, extra=s.cer.total == "bs+1")


def _ere(obs_dim: int, act_dim: int, s: ReplaySettings) -> Replay:
    replay = ere_replay(Storage(s.buffer_size, obs_dim, act_dim), s.ere)
    return EpisodicUpdates(replay) if s.ere.mode == "episodic" else replay


def _erm_needs_an2n(cfg: RunConfig) -> tuple[str, str] | None:
    if cfg.explore != "an2n":
        return "replay", ("erm needs --explore an2n: without AN2N no transition is key (use "
                          "--erm for both)")
    return None


def _cer_needs_two_rows(cfg: RunConfig) -> tuple[str, str] | None:
    if cfg.cer.total == "bs" and cfg.batch_size < 2:
        return "batch_size", "must be >= 2 with --replay cer (one row is the newest transition)"
    return None


REPLAYS: dict[str, ReplaySpec] = {spec.name: spec for spec in (
    single_buffer("uniform"), single_buffer("linear"), single_buffer("per"), single_buffer("lap"),
    # PAL samples uniformly; its correction is the critic loss
    ReplaySpec("pal", single_buffer("uniform").make, lambda s: ([s.buffer_size], "uniform"),
               groups=lambda s: frozenset({"lap"}), loss=lambda s: "pal"),
    # ERE's window is a sampler of its own, over one buffer, with uniform's loss and no tree
    ReplaySpec("ere", _ere, lambda s: ([s.buffer_size], "uniform"),
               groups=lambda s: frozenset({"ere"})),
    ReplaySpec("cer", _cer, lambda s: ([s.buffer_size], s.cer.base),
               groups=lambda s: frozenset({"cer"}), check=_cer_needs_two_rows),
    ReplaySpec("erm", lambda o, a, s: erm_replay(o, a, s), _erm_storages,
               groups=lambda s: frozenset({"erm"}), check=_erm_needs_an2n),
)}


def replay_spec(name: str) -> ReplaySpec:
    if name not in REPLAYS:
        raise ConfigError(f"no replay '{name}'; the replays are {', '.join(REPLAYS)}")
    return REPLAYS[name]


def groups(spec: ReplaySpec, s: ReplaySettings) -> frozenset[str]:
    """The settings groups a replay reads: its own and its sampler's."""
    return spec.groups(s) | sampler_spec(spec.storages(s)[1]).groups


def loss(spec: ReplaySpec, s: ReplaySettings) -> str:
    """The critic loss a replay asks for: its own, else its sampler's."""
    return spec.loss(s) or sampler_spec(spec.storages(s)[1]).loss
