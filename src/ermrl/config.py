"""Typed, documented configuration. `tyro` turns `RunConfig` into the `ermrl train` CLI.

Every default is the paper's (spec section 1 and 12) unless its docstring says otherwise. The resolved
config is written to `config.json` in every run folder. Stdlib only: this module is a leaf.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field, is_dataclass
from pathlib import Path
from typing import Any, Literal, get_args, get_origin, get_type_hints

# The one list of algorithm names: the CLI (through Algo), grids, the report and plots read it, and
# algos.REGISTRY must hold a learner of each (a test checks).
Algo = Literal["ddpg", "td3", "sac", "random"]
RANDOM = "random"  # the paper's Random row: evaluation of the uniform random policy, no learner
SETTINGS_GROUPS = ("td3", "sac", "erm", "an2n", "per", "lap", "ere", "cer")  # RunConfig's nested ones
LEARNERS: tuple[str, ...] = tuple(a for a in get_args(Algo) if a != RANDOM)
ReplayKind = Literal["uniform", "linear", "erm", "per", "lap", "pal", "ere", "cer"]
ExploreKind = Literal["gaussian", "an2n"]

VARIANT_NAME = re.compile(r"[a-z][a-z0-9_-]{0,39}")
# Named (replay, explore) pairs: the variants of sweeps, folder names and report rows.
VARIANTS: dict[str, tuple[str, str]] = {
    "base": ("uniform", "gaussian"),
    "erm": ("erm", "an2n"),
    "linear": ("linear", "gaussian"),
    "an2n": ("uniform", "an2n"),
    "per": ("per", "gaussian"),
    "lap": ("lap", "gaussian"),
    "pal": ("pal", "gaussian"),
    "ere": ("ere", "gaussian"),
    "cer": ("cer", "gaussian"),
}


# -- the constraint of each field, written beside it (checks.py applies them) -------------------
@dataclass(frozen=True)
class Check:
    """What one field's value must satisfy; None (an unset option) always does."""

    ok: Callable[[Any], bool]
    needs: str
    """The refusal's words after the flag: '--gamma must be in [0, 1], got 1.5'."""


def checked(default: Any, check: Check) -> Any:
    return field(default=default, metadata={"check": check})


def at_least(lo: float) -> Check:
    return Check(lambda v: v >= lo, f"must be >= {lo}")


def above(lo: float) -> Check:
    return Check(lambda v: v > lo, f"must be > {lo}")


def within(lo: float, hi: float, left: str = "[", right: str = "]") -> Check:
    """lo..hi, each end closed ('[', ']') or open ('(', ')'); NaN is never within."""
    def ok(v: float) -> bool:
        return (v >= lo if left == "[" else v > lo) and (v <= hi if right == "]" else v < hi)

    return Check(ok, f"must be in {left}{lo}, {hi}{right}")


POSITIVE = Check(lambda v: v > 0, "must be a positive integer")
POSITIVE_NUMBER = Check(lambda v: v > 0 and math.isfinite(v), "must be a positive number")
AT_LEAST_0, UNIT = at_least(0), within(0, 1)
WIDTHS = Check(lambda v: len(v) > 0 and all(h > 0 for h in v), "needs one or more positive widths")
STEPS = Check(lambda v: all(s >= 0 for s in v), "needs steps >= 0")
CUSTOM_NAME = Check(lambda v: VARIANT_NAME.fullmatch(v) is not None
                    and v not in (*VARIANTS, RANDOM),
                    "must be lower-case letters, digits, '-' or '_' (starting with a letter) "
                    "and not a built-in variant's name")


@dataclass(frozen=True)
class TD3Config:
    """TD3 extras (Fujimoto et al. 2018); noises are in units of max_action."""

    target_noise: float = checked(0.2, AT_LEAST_0)
    """Std of the target policy smoothing noise."""
    noise_clip: float = checked(0.5, AT_LEAST_0)
    """The smoothing noise is clipped to [-noise_clip, noise_clip]."""
    policy_delay: int = checked(2, at_least(1))
    """The actor and all targets are updated once every `policy_delay` critic updates."""


@dataclass(frozen=True)
class SACConfig:
    """SAC v2 extras (Haarnoja et al. 2018b)."""

    alpha: float | None = checked(None, AT_LEAST_0)
    """Fixed temperature; leave unset for the auto-tuned temperature (the default)."""
    init_alpha: float = checked(1.0, above(0))
    """Initial temperature when auto-tuned."""
    target_entropy: float | None = None
    """Target entropy of the auto-tuned temperature; unset means -dim(A)."""
    log_std_min: float = -20.0
    """Lower clamp of the actor's log std."""
    log_std_max: float = 2.0
    """Upper clamp of the actor's log std."""


@dataclass(frozen=True)
class ERMConfig:
    """ERM replay: two buffers, a scheduled key fraction, linear sampling (spec section 4)."""

    two_buffers: bool = True
    """Keep key and non-key transitions apart; off gives one buffer (ablation)."""
    within_buffer: Literal["linear", "uniform", "per", "lap"] = "linear"
    """How each buffer samples: by recency rank (linear, uniform), or by priority (per, lap:
    a sum tree per buffer, with the per/lap settings)."""
    key_capacity: int = checked(1_000_000, POSITIVE)
    """Capacity of the key buffer."""
    non_capacity: int = checked(1_000_000, POSITIVE)
    """Capacity of the non-key buffer."""
    prt_start: float = checked(0.4, UNIT)
    """Prt_t at t = 0 (Prt_t = prt_start + (prt_end - prt_start) t/T)."""
    prt_end: float = checked(0.2, UNIT)
    """Prt_t at t = T."""
    k_t_coef: float = checked(50.0, AT_LEAST_0)
    """K_t = k_t_coef * t/T."""
    schedule_mode: Literal["fraction", "count"] = "fraction"
    """How K_t is read: as a fraction of the batch (default) or as a number of samples."""
    min_key_size: int = checked(1, at_least(1))
    """No key samples are drawn while the key buffer holds fewer than this many transitions."""


@dataclass(frozen=True)
class AN2NConfig:
    """AN2N exploration: dilemma-state memory, key-state gate, noise on noise (spec section 3)."""

    n_small: float = checked(0.05, AT_LEAST_0)
    """DDPG/TD3: std of the small noise applied in every state (x max_action)."""
    n_big: float = checked(0.4, AT_LEAST_0)
    """DDPG/TD3: std of the big noise added on top in key states (x max_action)."""
    noise_combine: Literal["add", "replace"] = "add"
    """'add': small + big noise in key states; 'replace': big noise alone."""
    sac_key_scale: float = checked(1.5, above(0))
    """SAC: multiplier of the behaviour variance (or std: sac_scale_target) in key states."""
    sac_nonkey_scale: float = checked(0.5, above(0))
    """SAC: multiplier of the behaviour variance (or std: sac_scale_target) in non-key states."""
    sac_scale_target: Literal["std", "variance"] = "variance"
    """SAC: scale the variance by c ('variance': the std by sqrt(c), the paper's words) or the
    std by c ('std', the default until 2026-12-17); docs/decisions.md says why."""
    score: Literal[
        "return_to_go", "return_to_go_no_bootstrap", "critic_q", "episode_return"
    ] = "return_to_go"
    """How an evaluation state is scored; the lowest-scored states become dilemma states."""
    k_dilemma: int = checked(100, POSITIVE)
    """Dilemma states kept per evaluation round (or per episode with pool='episode')."""
    pool: Literal["round", "episode"] = "round"
    """Select the k lowest over the whole round, or per episode."""
    dilemma_capacity: int = checked(100_000, POSITIVE)
    """FIFO capacity of the dilemma memory, in states."""
    center: bool = False
    """Subtract a running observation mean before the cosine similarity."""
    gate: Literal["threshold", "quantile"] = "quantile"
    """Key if sim is in the top target_fraction of recent states ('quantile', the default: with
    SAC's variance reading it kept ahead of the threshold in the ablation) or if sim >= tau_sim
    ('threshold', the paper's "highly similar" with the spec's number); docs/decisions.md."""
    tau_sim: float = checked(0.95, within(-1, 1))
    """Cosine-similarity threshold of the threshold gate."""
    quantile_window: int = checked(10_000, at_least(100))
    """Number of recent similarities the quantile gate ranks against."""
    target_fraction: float | None = checked(0.1, within(0, 1, "(", ")"))
    """Quantile gate: share of states to flag; unset (None) follows the Prt_t schedule."""


@dataclass(frozen=True)
class PERConfig:
    """Prioritized experience replay, proportional (Schaul et al. 2016; spec 10.2)."""

    alpha: float = checked(0.6, AT_LEAST_0)
    """P(i) = p_i^alpha / sum_k p_k^alpha with p_i = |delta_i| + eps."""
    beta0: float = checked(0.4, UNIT)
    """Importance-sampling exponent at the first update, annealed linearly ..."""
    beta_end: float = checked(1.0, UNIT)
    """... to this at the last step."""
    eps: float = checked(1e-6, above(0))
    """Added to |delta| so that no transition's priority is zero."""
    weight_norm: Literal["buffer", "batch"] = "buffer"
    """Divide the weights by their maximum over the whole buffer (exact, a min-tree) or over the
    sampled batch (common in continuous-control code)."""


@dataclass(frozen=True)
class LAPConfig:
    """LAP and PAL (Fujimoto, Meger & Precup 2020; spec 10.4)."""

    alpha: float = checked(0.4, AT_LEAST_0)
    """LAP: P(i) proportional to max(|delta_i|, min_priority)^alpha; PAL's loss uses it too."""
    min_priority: float = checked(1.0, above(0))
    """Floor of a priority, and the Huber loss's threshold kappa."""


@dataclass(frozen=True)
class EREConfig:
    """Emphasizing recent experience (Wang & Ross 2019; spec 10.3)."""

    eta0: float = checked(0.996, within(0, 1, "("))
    """eta at t = 0; the k-th of K updates draws from the N * eta^(k * max_ep_len / K) newest."""
    eta_end: float = checked(1.0, within(0, 1, "("))
    """eta at t = T (1 = uniform over the buffer)."""
    c_min: int = checked(5000, at_least(1))
    """The window never shrinks below this many transitions (or the buffer size, if smaller)."""
    mode: Literal["episodic", "per_step"] = "episodic"
    """'episodic': after each episode, as many updates as it had steps (the paper); 'per_step':
    one update per step, k = (update mod max_ep_len) + 1."""
    max_ep_len: int = checked(1000, at_least(1))
    """The 1000 in the exponent (the envs' maximum episode length)."""


@dataclass(frozen=True)
class CERConfig:
    """Combined experience replay (Zhang & Sutton 2017; spec 10.5): the newest transition joins
    every batch."""

    base: Literal["uniform", "linear", "per"] = "uniform"
    """How the rest of the batch is drawn (per: with --per.* settings; the newest gets weight 1)."""
    total: Literal["bs", "bs+1"] = "bs"
    """'bs': bs - 1 drawn + the newest; 'bs+1': bs drawn + the newest."""


@dataclass(frozen=True)
class RunConfig:
    """One training run: `ermrl train` flags, `ermrl.train(RunConfig(...))` in Python.

    --erm is shorthand for the paper's method: --replay erm --explore an2n.
    """

    algo: Algo = "td3"
    """Learning algorithm; 'random' evaluates the uniform random policy (the paper's Random row)."""
    env: str = "HalfCheetah-v5"
    """Gymnasium env id, 'module:EnvId' (module registers it) or 'module:Class'."""
    total_steps: int = checked(1_000_000, POSITIVE)
    """Environment steps T, warm-up included."""
    seed: int = 0
    """Seed of everything: networks, noise, sampling, the training env (the eval env uses seed+100)."""
    out: Path | None = None
    """Run folder; default runs/<algo>-<variant>-<env>-s<seed>."""
    overwrite: bool = False
    """Replace a run already in --out."""

    replay: ReplayKind = "uniform"
    """Replay scheme: uniform, linear (recency-weighted), erm (key/non-key buffers), per
    (prioritized), lap / pal (loss-adjusted prioritization / its uniform twin), ere (recent
    experience), cer (newest transition in every batch). docs/replay.md."""
    explore: ExploreKind = "gaussian"
    """Exploration: gaussian (baseline noise / SAC sample) or an2n."""
    variant_name: str | None = checked(None, CUSTOM_NAME)
    """Name of a custom variant (a sweep grid's [variants.NAME]) in folder names and reports;
    unset: the built-in name of the (replay, explore) pair."""
    expl_noise: float = checked(0.1, AT_LEAST_0)
    """DDPG/TD3 baseline exploration std (x max_action); not used by SAC or AN2N."""

    warmup_steps: int = checked(10_000, AT_LEAST_0)
    """Uniform-random steps before learning starts."""
    batch_size: int = checked(100, POSITIVE)
    """Minibatch size (bs_sum)."""
    buffer_size: int = checked(1_000_000, POSITIVE)
    """Replay capacity (uniform and linear replay)."""
    hidden_sizes: tuple[int, ...] = checked((256, 256), WIDTHS)
    """Hidden layer widths of actor and critics."""
    lr: float = checked(1e-3, POSITIVE_NUMBER)
    """Adam learning rate of actor, critics and SAC temperature."""
    gamma: float = checked(0.99, UNIT)
    """Discount."""
    tau: float = checked(0.005, within(0, 1, "("))
    """Soft target update rate."""
    update_every: int = checked(1, POSITIVE)
    """Gradient updates happen every this many env steps after warm-up."""
    updates_per_step: int = checked(1, POSITIVE)
    """Updates at each such step, each on its own minibatch (SB3's gradient_steps; the
    update-to-data ratio is updates_per_step / update_every)."""
    max_episode_steps: int | None = checked(None, POSITIVE)
    """Override the env's time limit."""

    eval_every: int = checked(4000, POSITIVE)
    """Evaluate every this many env steps (and at step 0 and at the end)."""
    eval_episodes: int = checked(10, POSITIVE)
    """Deterministic episodes per evaluation."""
    log_every: int = checked(1000, POSITIVE)
    """Write a train.csv row every this many env steps."""
    tensorboard: bool = False
    """Also log to TensorBoard (needs the 'tensorboard' extra)."""
    progress: bool = True
    """Show a progress bar when stderr is a terminal."""
    cpu: int | Literal["auto"] | None = None
    """Hold the run's process to this core (Linux); 'auto': to a core no other ermrl run holds
    (its affinity as it is if every core is taken), for runs started side by side by hand.
    Unset: free, so that a lone run's XLA pool computes on every core (docs/performance.md); a
    sweep holds each of its workers to a core of its own."""
    checkpoint_every: int = checked(50_000, Check(lambda v: v >= 0, "must be >= 0 (0 turns "
                                                  "periodic checkpoints off)"))
    """Write a checkpoint at the first episode boundary after every this many steps (and on
    SIGINT/SIGTERM); 0 turns the periodic ones off. `ermrl resume` continues from it exactly."""
    keep_checkpoint: bool = False
    """Keep the last checkpoint (replay buffers included) after the run finishes."""
    record_states: tuple[int, ...] = checked((), STEPS)
    """Save the evaluation states and their Q values at the first evaluation at or after each
    of these steps (states/step_<t>.npz; the paper's Figure 1 diagnostic)."""

    td3: TD3Config = field(default_factory=TD3Config)
    sac: SACConfig = field(default_factory=SACConfig)
    erm: ERMConfig = field(default_factory=ERMConfig)
    an2n: AN2NConfig = field(default_factory=AN2NConfig)
    per: PERConfig = field(default_factory=PERConfig)
    lap: LAPConfig = field(default_factory=LAPConfig)
    ere: EREConfig = field(default_factory=EREConfig)
    cer: CERConfig = field(default_factory=CERConfig)

    @property
    def critic_loss(self) -> Literal["mse", "huber", "pal"]:
        """LAP trains its critics with a Huber loss and PAL with its own; every other replay
        with (importance-weighted) squared TD error."""
        erm_lap = self.replay == "erm" and self.erm.within_buffer == "lap"
        return "huber" if erm_lap else {"lap": "huber", "pal": "pal"}.get(  # type: ignore[return-value]
            self.replay, "mse")

    @property
    def updates_per_episode(self) -> bool:
        """ERE's paper mode: the updates of an episode all run when it ends."""
        return self.replay == "ere" and self.ere.mode == "episodic"

    @property
    def groups_read(self) -> frozenset[str]:
        """The settings groups (td3, sac, erm, ...) this run's numbers depend on. The others are
        recorded in config.json but compared nowhere, so a run made before one of their defaults
        changed still counts as the same run (a sweep's skip, a resume's check)."""
        if self.algo == RANDOM:
            return frozenset()
        g = {self.algo} & {"td3", "sac"}
        if self.replay == "erm" or self.explore == "an2n":
            g.add("erm")  # AN2N's key schedule (prt_start, prt_end) lives in erm
        if self.explore == "an2n":
            g.add("an2n")
        within = self.erm.within_buffer if self.replay == "erm" else None
        if self.replay == "per" or within == "per" or (self.replay == "cer" and self.cer.base == "per"):
            g.add("per")
        if self.replay in ("lap", "pal") or within == "lap":
            g.add("lap")
        g |= {self.replay} & {"ere", "cer"}
        return frozenset(g)

    @property
    def variant(self) -> str:
        """Short name of the replay/exploration choice, used in folder names and reports."""
        if self.algo == RANDOM:
            return RANDOM
        if self.variant_name is not None:
            return self.variant_name
        for name, pair in VARIANTS.items():
            if pair == (self.replay, self.explore):
                return name
        return f"{self.replay}+{self.explore}"

    @property
    def name(self) -> str:
        """<algo>-<variant>-<env>-s<seed> (just random-<env>-s<seed> for the random policy)."""
        env = self.env.replace(":", "_").replace("/", "_")
        head = RANDOM if self.algo == RANDOM else f"{self.algo}-{self.variant}"
        return f"{head}-{env}-s{self.seed}"

    def run_dir(self) -> Path:
        return Path(self.out) if self.out is not None else Path("runs") / self.name


def validate(cfg: RunConfig) -> None:
    """Refuse bad values up front, before anything is written (the checks: checks.py)."""
    from ermrl.checks import check_config

    check_config(cfg)


def to_dict(cfg: RunConfig) -> dict[str, Any]:
    d = dataclasses.asdict(cfg)
    d["out"] = None if cfg.out is None else str(cfg.out)
    d["hidden_sizes"] = list(cfg.hidden_sizes)
    d["record_states"] = list(cfg.record_states)
    return d


def from_dict(d: dict[str, Any]) -> RunConfig:
    """Inverse of `to_dict` (config.json -> RunConfig); unknown keys are an error."""
    d = dict(d)
    hints = get_type_hints(RunConfig)  # read off the fields, so a new group needs no entry here
    kw: dict[str, Any] = {k: t(**d.pop(k, {})) for k, t in hints.items() if is_dataclass(t)}
    if d.get("out") is not None:
        d["out"] = Path(d["out"])
    for k in d:
        if get_origin(hints.get(k)) is tuple:
            d[k] = tuple(d[k])
    return RunConfig(**d, **kw)
