"""ermrl.sb3's options go through RunConfig's checks (ermrl.sb3.options): one line naming the option
and its value, before anything is allocated."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from ermrl.core.errors import ConfigError
from ermrl.sb3 import (
    ERMSAC,
    ERMTD3,
    PERTD3,
    CERReplayBuffer,
    EREReplayBuffer,
    ERMReplayBuffer,
    LAPReplayBuffer,
    LinearReplayBuffer,
    PrioritizedReplayBuffer,
)

OBS, ACT = spaces.Box(-1, 1, (3,), np.float32), spaces.Box(-1, 1, (2,), np.float32)
# A buffer this size cannot be allocated (10^12 rows): a refusal must come before the arrays.
HUGE = 10**12


@pytest.mark.parametrize("cls, options, message", [
    (PrioritizedReplayBuffer, dict(per=dict(alpha=-1)),
     "PrioritizedReplayBuffer: per.alpha must be >= 0, got -1"),
    (PrioritizedReplayBuffer, dict(per=dict(beta0=5)),
     "PrioritizedReplayBuffer: per.beta0 must be in [0, 1], got 5"),
    (PrioritizedReplayBuffer, dict(per=dict(weight_norm="bogus")),
     "PrioritizedReplayBuffer: per.weight_norm must be one of buffer, batch, got 'bogus'"),
    (PrioritizedReplayBuffer, dict(per=dict(alpha="0.6")),
     "PrioritizedReplayBuffer: per.alpha must be float, got '0.6'"),
    (LAPReplayBuffer, dict(lap=dict(min_priority=0)),
     "LAPReplayBuffer: lap.min_priority must be > 0, got 0"),
    (EREReplayBuffer, dict(total_timesteps=9, ere=dict(mode="bogus")),
     "EREReplayBuffer: ere.mode must be one of episodic, per_step, got 'bogus'"),
    (EREReplayBuffer, dict(total_timesteps=9, ere=dict(c_min=0)),
     "EREReplayBuffer: ere.c_min must be >= 1, got 0"),
    (EREReplayBuffer, dict(total_timesteps=-5),
     "EREReplayBuffer: total_timesteps must be a positive integer, got -5"),
    (ERMReplayBuffer, dict(total_timesteps=9, erm=dict(within_buffer="bogus")),
     "ERMReplayBuffer: erm.within_buffer must be one of linear, uniform, per, lap or an import "
     "path 'package.module:NAME' (docs/extending.md), got 'bogus'"),
    (ERMReplayBuffer, dict(total_timesteps="9"),
     "ERMReplayBuffer: total_timesteps must be int, got '9'"),
    (ERMReplayBuffer, dict(totl_timesteps=9),
     "ERMReplayBuffer has no option totl_timesteps (did you mean total_timesteps?); "
     "it takes erm, total_timesteps, seed, n_steps, gamma"),
    (ERMReplayBuffer, dict(total_timesteps=9, erm=dict(prt_strat=0.3)),
     "ERMReplayBuffer: erm (an ERMConfig) has no field prt_strat (did you mean prt_start?); "
     "it takes two_buffers, within_buffer, key_capacity, non_capacity, prt_start, prt_end, "
     "k_t_coef, schedule_mode, min_key_size"),
    (CERReplayBuffer, dict(cer=dict(total="bs+2")),
     "CERReplayBuffer: cer.total must be one of bs, bs+1, got 'bs+2'"),
    (CERReplayBuffer, dict(cer="uniform"),
     "CERReplayBuffer: cer must be a CERConfig or a dict of its fields, got 'uniform'"),
    (LinearReplayBuffer, dict(seed=1.5), "LinearReplayBuffer: seed must be int, got 1.5"),
])
def test_buffer_options_are_refused_as_the_cli_refuses_them(cls, options, message):
    with pytest.raises(ValueError) as e:
        cls(HUGE, OBS, ACT, device="cpu", priorities=True, **options)
    assert str(e.value) == message
    assert isinstance(e.value, ConfigError)  # the CLI's error type too


@pytest.mark.parametrize("make, message", [
    (lambda: ERMTD3("MlpPolicy", "NoSuchEnv-v0", an2n=dict(n_big=-1)),
     "ERMTD3: an2n.n_big must be >= 0, got -1"),
    (lambda: ERMTD3("MlpPolicy", "NoSuchEnv-v0", an2n=dict(gate="bogus")),
     "ERMTD3: an2n.gate must be one of threshold, quantile, got 'bogus'"),
    (lambda: ERMSAC("MlpPolicy", "NoSuchEnv-v0", eval_every=0),
     "ERMSAC: eval_every must be a positive integer, got 0"),
    (lambda: ERMTD3("MlpPolicy", "NoSuchEnv-v0", eval_episodes=2.5),
     "ERMTD3: eval_episodes must be int, got 2.5"),
    (lambda: ERMTD3("MlpPolicy", "NoSuchEnv-v0", eval_evry=10),
     "ERMTD3 has no option eval_evry (did you mean eval_every?); it takes the arguments of "
     "SB3's TD3 and ermrl's own"),
    (lambda: ERMTD3("MlpPolicy", "NoSuchEnv-v0",
                    replay_buffer_kwargs=dict(erm=dict(prt_start=2))),
     "ERMReplayBuffer: erm.prt_start must be in [0, 1], got 2"),
    (lambda: PERTD3("MlpPolicy", "NoSuchEnv-v0", replay_buffer_kwargs=dict(per=dict(alpha="0.6"))),
     "PrioritizedReplayBuffer: per.alpha must be float, got '0.6'"),
    (lambda: PERTD3("MlpPolicy", "NoSuchEnv-v0", replay_buffer_kwargs=dict(alpah=0.6)),
     "PrioritizedReplayBuffer has no option alpah (did you mean per=dict(alpha=...)?); it takes "
     "per, total_timesteps, seed, n_steps, gamma"),
])
def test_algorithm_options_are_refused_before_the_env_is_made(make, message):
    """The env id does not exist: a refusal that names the option came before SB3 made it."""
    with pytest.raises(ValueError) as e:
        make()
    assert str(e.value) == message


def test_a_combination_check_of_the_cli_applies():
    """RunConfig's check that CER needs two rows, with the batch size of the algorithm that
    builds the buffer."""
    from stable_baselines3 import TD3

    with pytest.raises(ValueError) as e:
        TD3("MlpPolicy", "Pendulum-v1", batch_size=1, replay_buffer_class=CERReplayBuffer)
    assert str(e.value) == ("CERReplayBuffer: batch_size must be >= 2 with this buffer (one row "
                            "is the newest transition)")
    # with one row more, a batch of one is the CLI's accepted case too
    TD3("MlpPolicy", "Pendulum-v1", batch_size=1, replay_buffer_class=CERReplayBuffer,
        replay_buffer_kwargs=dict(cer=dict(total="bs+1")), buffer_size=100)


def test_ere_defaults_to_per_step_when_a_dict_leaves_mode_out():
    buf = EREReplayBuffer(100, OBS, ACT, device="cpu", total_timesteps=9, ere=dict(c_min=10))
    assert (buf.ere.mode, buf.ere.c_min) == ("per_step", 10)
