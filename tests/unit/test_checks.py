"""Each field's constraint lives beside it (config.checked); these tests hold that together: every
numeric field has one or is named here as free, and each Check refuses exactly its bad values."""

import dataclasses
import math

import pytest

from ermrl.core import results
from ermrl.core.checks import validate
from ermrl.core.config import (
    SETTINGS_GROUPS,
    AN2NConfig,
    EREConfig,
    RunConfig,
    SACConfig,
    TD3Config,
)
from ermrl.core.errors import ConfigError
from ermrl.core.fields import at_least, within

# Numeric fields that take any value of their type (or that a combination or the machine checks).
FREE = {"cpu", "sac.target_entropy", "sac.log_std_min", "sac.log_std_max"}


def numeric_fields(obj, prefix=""):
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            yield from numeric_fields(v, f"{prefix}{f.name}.")
        elif f.type in ("int", "float", "int | None", "float | None", "tuple[int, ...]",
                        "int | Literal['auto'] | None"):
            yield prefix + f.name, f


def test_every_numeric_field_has_a_check_or_is_named_free():
    fields = dict(numeric_fields(RunConfig()))
    unchecked = {n for n, f in fields.items() if "check" not in f.metadata}
    assert unchecked == FREE
    assert len(fields) - len(FREE) >= 40  # the walk really reached the nested groups


def test_settings_groups_are_runconfigs_nested_groups():
    nested = [f.name for f in dataclasses.fields(RunConfig)
              if dataclasses.is_dataclass(getattr(RunConfig(), f.name))]
    assert tuple(nested) == (*SETTINGS_GROUPS, "wandb")  # W&B's: where a run is shown only
    assert "wandb" in results.PRESENTATION


def test_defaults_pass_their_own_checks():
    validate(RunConfig())


def test_bounds_open_and_closed():
    closed, half = within(0, 1), within(0, 1, "(")
    assert closed.ok(0) and closed.ok(1) and not closed.ok(1.0000001) and not closed.ok(math.nan)
    assert not half.ok(0) and half.ok(1e-9) and half.ok(1)
    assert at_least(1).ok(1) and not at_least(1).ok(0) and not at_least(0).ok(math.nan)
    assert half.needs == "must be in (0, 1]"


@pytest.mark.parametrize(("cfg", "says"), [
    (RunConfig(tau=0.0), "--tau must be in (0, 1], got 0.0"),
    (RunConfig(seed=2**63), f"--seed must be in [0, 2**63 - 1], got {2**63}"),
    (RunConfig(lr=math.inf), "--lr must be a positive number, got inf"),
    (RunConfig(td3=TD3Config(noise_clip=-0.1)), "--td3.noise-clip must be >= 0, got -0.1"),
    (RunConfig(sac=SACConfig(init_alpha=0.0)), "--sac.init-alpha must be > 0, got 0.0"),
    (RunConfig(an2n=AN2NConfig(quantile_window=99)), "--an2n.quantile-window must be >= 100, got 99"),
    (RunConfig(ere=EREConfig(eta_end=0.0)), "--ere.eta-end must be in (0, 1], got 0.0"),
    (RunConfig(record_states=(5, -1)), "--record-states needs steps >= 0, got [5, -1]"),
    (RunConfig(variant_name="base"), "not a built-in variant's name, got 'base'"),
    (RunConfig(sac=SACConfig(log_std_min=2.0)), "--sac.log-std-min must be below"),
])
def test_each_refusal_names_its_flag_and_value(cfg, says):
    with pytest.raises(ConfigError, match=None) as e:
        validate(cfg)
    assert says in str(e.value)


def test_unset_options_are_not_checked():
    validate(RunConfig(max_episode_steps=None, sac=SACConfig(alpha=None),
                           an2n=AN2NConfig(target_fraction=None)))
