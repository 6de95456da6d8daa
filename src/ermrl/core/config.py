"""Typed, documented configuration. `tyro` turns `RunConfig` into the `ermrl train` CLI.

Every default is the paper's (docs/method.md §1) unless its docstring says otherwise. The resolved
config is written to `config.json` in every run folder. Stdlib only; the settings groups live in
settings.py, the constraint vocabulary in fields.py, and checks.py applies them.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from dataclasses import dataclass, field, is_dataclass
from pathlib import Path
from typing import Any, Literal, get_args, get_origin, get_type_hints

from ermrl.core.fields import (
    AT_LEAST_0,
    ENV_ID,
    EPISODE_STEPS,
    N_STEP,
    POSITIVE,
    POSITIVE_NUMBER,
    SEED,
    STEPS,
    UNIT,
    WIDTHS,
    Check,
    checked,
    is_import_path,
    kind_check,
    within,
)
from ermrl.core.settings import (
    AN2NConfig,
    CERConfig,
    EREConfig,
    ERMConfig,
    LAPConfig,
    PERConfig,
    SACConfig,
    TD3Config,
    WandbConfig,
)

# The CLI's vocabulary of built-in kinds (tyro offers these choices); each is declared, with
# what it does, in its own package (algos.ALGOS, replay.REPLAYS, explore.EXPLORERS; a test checks
# they agree). --algo and --replay also take an import path, 'package.module:NAME', naming a
# declaration in the user's own package (docs/extending.md; training/plugins.py loads it).
Algo = Literal["ddpg", "td3", "sac", "random"]
RANDOM = "random"  # the paper's Random row: evaluation of the uniform random policy, no learner
# the nested groups a run's numbers may read (the other one, wandb, says only where it is shown)
SETTINGS_GROUPS = ("td3", "sac", "erm", "an2n", "per", "lap", "ere", "cer")
LEARNERS: tuple[str, ...] = tuple(a for a in get_args(Algo) if a != RANDOM)
ReplayKind = Literal["uniform", "linear", "erm", "per", "lap", "pal", "ere", "cer"]
ExploreKind = Literal["gaussian", "an2n"]


def kind_name(kind: str) -> str:
    """What folder names and reports call a kind: a built-in's name, an import path's NAME in
    lower case (its declaration must carry that name, which plugins.py checks): the folder name
    is then known from the config alone, without importing anything."""
    return kind.rpartition(":")[2].lower() if is_import_path(kind) else kind


ALGO = kind_check(get_args(Algo))
REPLAY = kind_check(get_args(ReplayKind))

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


CUSTOM_NAME = Check(lambda v: VARIANT_NAME.fullmatch(v) is not None
                    and v not in (*VARIANTS, RANDOM),
                    "must be lower-case letters, digits, '-' or '_' (starting with a letter) "
                    "and not a built-in variant's name")


@dataclass(frozen=True)
class RunConfig:
    """One training run: `ermrl train` flags, `ermrl.train(RunConfig(...))` in Python.

    --erm is shorthand for the paper's method: --replay erm --explore an2n.
    """

    algo: Algo | str = checked("td3", ALGO)
    """Learning algorithm; 'random' evaluates the uniform random policy (the paper's Random row);
    an import path 'package.module:NAME' names an algorithm of your own (docs/extending.md)."""
    env: str = checked("HalfCheetah-v5", ENV_ID)
    """Gymnasium env id, 'module:EnvId' (module registers it) or 'module:Class'."""
    total_steps: int = checked(1_000_000, POSITIVE)
    """Environment steps T, warm-up included."""
    seed: int = checked(0, SEED)
    """Seed of everything: networks, noise, sampling, the training env (the eval env uses seed+100)."""
    out: Path | None = None
    """Run folder; default runs/<algo>-<variant>-<env>-s<seed>."""
    overwrite: bool = False
    """Replace a run already in --out."""

    replay: ReplayKind | str = checked("uniform", REPLAY)
    """Replay scheme: uniform, linear (recency-weighted), per (prioritized), erm (key/non-key
    buffers), lap / pal (loss-adjusted prioritization / its uniform twin), ere (recent
    experience), cer (newest transition in every batch). docs/replay.md. 'package.module:NAME':
    a replay or sampler of your own (docs/extending.md)."""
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
    n_step: int = checked(1, N_STEP)
    """n-step returns: each stored transition sums up to this many rewards, cut at an episode's
    end (terminal or time limit), and bootstraps with gamma^n' (every replay; docs/replay.md).
    The paper's one-step transitions are n_step 1."""
    tau: float = checked(0.005, within(0, 1, "("))
    """Soft target update rate."""
    update_every: int = checked(1, POSITIVE)
    """Gradient updates happen every this many env steps after warm-up."""
    updates_per_step: int = checked(1, POSITIVE)
    """Updates at each such step, each on its own minibatch (SB3's gradient_steps; the
    update-to-data ratio is updates_per_step / update_every)."""
    max_episode_steps: int | None = checked(None, EPISODE_STEPS)
    """Override the env's time limit."""

    eval_every: int = checked(4000, POSITIVE)
    """Evaluate every this many env steps (and at step 0 and at the end)."""
    eval_episodes: int = checked(10, within(1, 10_000))
    """Deterministic episodes per evaluation (eval.csv has a column for each)."""
    log_every: int = checked(1000, POSITIVE)
    """Write a train.csv row every this many env steps."""
    tensorboard: bool = False
    """Also log to TensorBoard (needs the 'tensorboard' extra)."""
    track: Literal["wandb"] | None = None
    """Also log to Weights & Biases (needs the 'wandb' extra; where: --wandb.*): the config,
    every train.csv and eval.csv row, one W&B run across resumes."""
    progress: bool = True
    """Show a progress bar when stderr is a terminal."""
    cpu: int | Literal["auto"] | None = None
    """Hold the run's process to this core (Linux); 'auto': to a core no other ermrl run holds,
    or its affinity as it is if every core is taken, for runs started side by side by hand.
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
    wandb: WandbConfig = field(default_factory=WandbConfig)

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
        return f"{kind_name(self.replay)}+{self.explore}"

    @property
    def name(self) -> str:
        """<algo>-<variant>-<env>-s<seed> (just random-<env>-s<seed> for the random policy)."""
        env = self.env.replace(":", "_").replace("/", "_")
        head = RANDOM if self.algo == RANDOM else f"{kind_name(self.algo)}-{self.variant}"
        return f"{head}-{env}-s{self.seed}"

    def run_dir(self) -> Path:
        return Path(self.out) if self.out is not None else Path("runs") / self.name


def to_dict(cfg: RunConfig) -> dict[str, Any]:
    d = dataclasses.asdict(cfg)
    d["out"] = None if cfg.out is None else str(cfg.out)
    d["hidden_sizes"] = list(cfg.hidden_sizes)
    d["record_states"] = list(cfg.record_states)
    return d


@functools.cache
def with_groups(groups: tuple[tuple[str, type], ...]) -> type[RunConfig]:
    """RunConfig with the settings groups of kinds from the user's own package, (name, its
    dataclass) each: `--NAME.*` on the CLI, `NAME` in config.json and in a grid's tables. A
    class made once per set of groups, so equal configs are of one class."""
    if not groups:
        return RunConfig
    own = {f.name for f in dataclasses.fields(RunConfig)}
    if clash := [n for n, _ in groups if n in own]:
        raise ValueError(f"a plugin's settings group may not be named {', '.join(clash)}: "
                         "RunConfig has a field of that name")
    return dataclasses.make_dataclass(
        "RunConfig", [(n, t, field(default_factory=t)) for n, t in groups], bases=(RunConfig,),
        frozen=True, namespace={"__doc__": RunConfig.__doc__, "__module__": __name__})


def plugin_groups(cfg: RunConfig) -> dict[str, Any]:
    """The settings groups a config holds beyond RunConfig's own (with_groups'), by name."""
    own = {f.name for f in dataclasses.fields(RunConfig)}
    return {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.name not in own}


def from_dict(d: dict[str, Any], cls: type[RunConfig] = RunConfig) -> RunConfig:
    """Inverse of `to_dict` (config.json -> RunConfig, or `cls`, a `with_groups` class);
    unknown keys are an error."""
    d = dict(d)
    hints = get_type_hints(cls)  # read off the fields, so a new group needs no entry here
    kw: dict[str, Any] = {k: t(**d.pop(k, {})) for k, t in hints.items()
                          if isinstance(t, type) and is_dataclass(t)}
    if d.get("out") is not None:
        d["out"] = Path(d["out"])
    for k in d:
        if get_origin(hints.get(k)) is tuple:
            d[k] = tuple(d[k])
    return cls(**d, **kw)
