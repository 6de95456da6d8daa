"""The settings groups of a run (`--td3.*`, `--sac.*`, `--erm.*`, `--an2n.*`, `--per.*`,
`--lap.*`, `--ere.*`, `--cer.*`): each a frozen dataclass whose fields carry their constraint.
Components take their own group, never the whole RunConfig. Defaults are the paper's (spec
sections 1 and 12) unless a docstring says otherwise."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from ermrl.core.fields import (
    AT_LEAST_0,
    POSITIVE,
    UNIT,
    Check,
    above,
    at_least,
    checked,
    kind_check,
    within,
)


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
    """ERM replay: two buffers, a scheduled key fraction, linear sampling (docs/method.md §5-§6)."""

    two_buffers: bool = True
    """Keep key and non-key transitions apart; off gives one buffer (ablation)."""
    within_buffer: Literal["linear", "uniform", "per", "lap"] | str = checked(
        "linear", kind_check(("linear", "uniform", "per", "lap")))
    """How each buffer samples: by recency rank (linear, uniform), or by priority (per, lap:
    a sum tree per buffer, with the per/lap settings); 'package.module:NAME': a sampler of your
    own (docs/extending.md)."""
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
    """AN2N exploration: dilemma-state memory, key-state gate, noise on noise (docs/method.md §2-§4)."""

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
    std by c ('std'); docs/decisions.md says why the variance."""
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
    """Key if sim is in the top target_fraction of recent states ('quantile', the default, for
    its calibration: it flags a like share of the steps on every task) or if sim >= tau_sim
    with 'threshold', the paper's "highly similar" with a guessed number (docs/method.md §3).
    On returns the two are not distinguishable in the ablation; docs/decisions.md."""
    tau_sim: float = checked(0.95, within(-1, 1))
    """Cosine-similarity threshold of the threshold gate."""
    quantile_window: int = checked(10_000, at_least(100))
    """Number of recent similarities the quantile gate ranks against."""
    target_fraction: float | None = checked(0.1, within(0, 1, "(", ")"))
    """Quantile gate: share of states to flag; unset (None) follows the Prt_t schedule."""


@dataclass(frozen=True)
class PERConfig:
    """Prioritized experience replay, proportional (Schaul et al. 2016; docs/method.md §8)."""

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
    """LAP and PAL (Fujimoto, Meger & Precup 2020; docs/method.md §8)."""

    alpha: float = checked(0.4, AT_LEAST_0)
    """LAP: P(i) proportional to max(|delta_i|, min_priority)^alpha; PAL's loss uses it too."""
    min_priority: float = checked(1.0, above(0))
    """Floor of a priority, and the Huber loss's threshold kappa."""


@dataclass(frozen=True)
class EREConfig:
    """Emphasizing recent experience (Wang & Ross 2019; docs/method.md §8)."""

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
    """Combined experience replay (Zhang & Sutton 2017; docs/method.md §8): the newest transition joins
    every batch."""

    base: Literal["uniform", "linear", "per"] = "uniform"
    """How the rest of the batch is drawn (per: with --per.* settings; the newest gets weight 1)."""
    total: Literal["bs", "bs+1"] = "bs"
    """'bs': bs - 1 drawn + the newest; 'bs+1': bs drawn + the newest."""


TEXT = Check(lambda v: 0 < len(v) <= 128 and v.isprintable(),
             "must be 1 to 128 printable characters")


@dataclass(frozen=True)
class WandbConfig:
    """Where --track wandb logs (docs/usage.md, experiment tracking). Presentation only: a
    resume and a sweep's skip never compare it."""

    project: str = checked("ermrl", TEXT)
    """W&B project."""
    entity: str | None = checked(None, TEXT)
    """W&B entity (a user or team); unset: your default one."""
    group: str | None = checked(None, TEXT)
    """W&B group of runs; a sweep sets its grid's name (each run's job type is its algorithm and
    variant)."""
