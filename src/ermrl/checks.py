"""The value checks of a RunConfig (config.validate calls them): each refusal is one line that
names the flag and what it needs. Types are checked first (typecheck.py), then ranges and the
combinations that make no sense.
"""

from __future__ import annotations

import math
import os

from ermrl.config import VARIANT_NAME, VARIANTS, RunConfig
from ermrl.errors import ConfigError
from ermrl.typecheck import check_types


def _check(ok: bool, flag: str, why: str) -> None:
    if not ok:
        raise ConfigError(f"--{flag.replace('_', '-')} {why}")


def check_config(cfg: RunConfig) -> None:
    """Refuse bad values up front, before anything is written; one line naming the flag."""
    check_types(cfg)
    c = cfg
    _check(c.total_steps > 0, "total_steps", f"must be a positive integer, got {c.total_steps}")
    _check(c.batch_size > 0, "batch_size", f"must be a positive integer, got {c.batch_size}")
    _check(c.warmup_steps >= 0, "warmup_steps", f"must be >= 0, got {c.warmup_steps}")
    _check(c.buffer_size > 0, "buffer_size", f"must be a positive integer, got {c.buffer_size}")
    _check(c.eval_every > 0, "eval_every", f"must be a positive integer, got {c.eval_every}")
    _check(c.eval_episodes > 0, "eval_episodes", f"must be a positive integer, got {c.eval_episodes}")
    _check(c.log_every > 0, "log_every", f"must be a positive integer, got {c.log_every}")
    _check(c.update_every > 0, "update_every", f"must be a positive integer, got {c.update_every}")
    _check(c.updates_per_step > 0, "updates_per_step",
           f"must be a positive integer, got {c.updates_per_step}")
    _check(len(c.hidden_sizes) > 0 and all(h > 0 for h in c.hidden_sizes), "hidden_sizes",
           f"needs one or more positive widths, got {list(c.hidden_sizes)}")
    _check(c.lr > 0 and math.isfinite(c.lr), "lr", f"must be a positive number, got {c.lr}")
    _check(0.0 <= c.gamma <= 1.0, "gamma", f"must be in [0, 1], got {c.gamma}")
    _check(0.0 < c.tau <= 1.0, "tau", f"must be in (0, 1], got {c.tau}")
    _check(c.expl_noise >= 0, "expl_noise", f"must be >= 0, got {c.expl_noise}")
    _check(c.max_episode_steps is None or c.max_episode_steps > 0, "max_episode_steps",
           f"must be a positive integer, got {c.max_episode_steps}")
    _check(c.td3.policy_delay > 0, "td3.policy_delay", f"must be >= 1, got {c.td3.policy_delay}")
    _check(c.td3.target_noise >= 0 and c.td3.noise_clip >= 0, "td3.target_noise",
           "and --td3.noise-clip must be >= 0")
    _check(c.sac.alpha is None or c.sac.alpha >= 0, "sac.alpha", f"must be >= 0, got {c.sac.alpha}")
    _check(c.sac.init_alpha > 0, "sac.init_alpha", f"must be > 0, got {c.sac.init_alpha}")
    _check(c.sac.log_std_min < c.sac.log_std_max, "sac.log_std_min",
           "must be below --sac.log-std-max")
    _check(c.checkpoint_every >= 0, "checkpoint_every",
           f"must be >= 0 (0 turns periodic checkpoints off), got {c.checkpoint_every}")
    _check(all(s >= 0 for s in c.record_states), "record_states",
           f"needs steps >= 0, got {list(c.record_states)}")
    _check_cpu(c.cpu)
    _check(c.algo != "random" or (c.replay, c.explore) == VARIANTS["base"], "algo",
           "random acts uniformly at random: it takes no --replay, --explore or --erm")
    _check(c.variant_name is None or (VARIANT_NAME.fullmatch(c.variant_name) is not None
                                      and c.variant_name not in (*VARIANTS, "random")),
           "variant_name", "must be lower-case letters, digits, '-' or '_' (starting with a "
           f"letter) and not a built-in variant's name, got '{c.variant_name}'")
    _validate_method(c)


def _validate_method(c: RunConfig) -> None:
    a, e = c.an2n, c.erm
    _check(not (c.replay == "erm" and c.explore != "an2n"), "replay",
           "erm needs --explore an2n: without AN2N no transition is key (use --erm for both)")
    _check(a.n_small >= 0 and a.n_big >= 0, "an2n.n_small", "and --an2n.n-big must be >= 0")
    _check(a.sac_key_scale > 0 and a.sac_nonkey_scale > 0, "an2n.sac_key_scale",
           "and --an2n.sac-nonkey-scale must be > 0")
    _check(a.k_dilemma > 0, "an2n.k_dilemma", f"must be a positive integer, got {a.k_dilemma}")
    _check(a.dilemma_capacity > 0, "an2n.dilemma_capacity",
           f"must be a positive integer, got {a.dilemma_capacity}")
    _check(-1.0 <= a.tau_sim <= 1.0, "an2n.tau_sim", f"must be in [-1, 1], got {a.tau_sim}")
    _check(a.quantile_window >= 100, "an2n.quantile_window",
           f"must be >= 100, got {a.quantile_window}")
    _check(a.target_fraction is None or 0.0 < a.target_fraction < 1.0, "an2n.target_fraction",
           f"must be in (0, 1), got {a.target_fraction}")
    _check(e.key_capacity > 0 and e.non_capacity > 0, "erm.key_capacity",
           "and --erm.non-capacity must be positive")
    _check(0.0 <= e.prt_start <= 1.0 and 0.0 <= e.prt_end <= 1.0, "erm.prt_start",
           "and --erm.prt-end must be in [0, 1]")
    _check(e.k_t_coef >= 0, "erm.k_t_coef", f"must be >= 0, got {e.k_t_coef}")
    _check(e.min_key_size >= 1, "erm.min_key_size", f"must be >= 1, got {e.min_key_size}")
    _validate_baselines(c)


def _validate_baselines(c: RunConfig) -> None:
    p, lap, ere = c.per, c.lap, c.ere
    _check(p.alpha >= 0, "per.alpha", f"must be >= 0, got {p.alpha}")
    _check(0.0 <= p.beta0 <= 1.0 and 0.0 <= p.beta_end <= 1.0, "per.beta0",
           "and --per.beta-end must be in [0, 1]")
    _check(p.eps > 0, "per.eps", f"must be > 0, got {p.eps}")
    _check(lap.alpha >= 0, "lap.alpha", f"must be >= 0, got {lap.alpha}")
    _check(lap.min_priority > 0, "lap.min_priority", f"must be > 0, got {lap.min_priority}")
    _check(0.0 < ere.eta0 <= 1.0 and 0.0 < ere.eta_end <= 1.0, "ere.eta0",
           "and --ere.eta-end must be in (0, 1]")
    _check(ere.c_min >= 1, "ere.c_min", f"must be >= 1, got {ere.c_min}")
    _check(ere.max_ep_len >= 1, "ere.max_ep_len", f"must be >= 1, got {ere.max_ep_len}")
    _check(not (c.replay == "cer" and c.cer.total == "bs" and c.batch_size < 2), "batch_size",
           "must be >= 2 with --replay cer (one row is the newest transition)")


def _check_cpu(cpu: int | None) -> None:
    if cpu is None:
        return
    _check(hasattr(os, "sched_setaffinity"), "cpu", "needs Linux (sched_setaffinity); leave it "
           "unset here")
    cores = sorted(os.sched_getaffinity(0))
    _check(cpu in cores, "cpu", f"must be one of the cores this process may use "
           f"({', '.join(map(str, cores))}), got {cpu}")
