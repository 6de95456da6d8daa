"""The options of ermrl.sb3's buffers and algorithms, checked as `ermrl train` checks its flags.

There are no rules of its own here: an option is put into the `RunConfig` field it stands for
(`per=dict(alpha=...)` into `per.alpha`, a buffer's `total_timesteps` into `total_steps`) and
`ermrl.core.checks.validate` refuses it, types, field constraints and combination checks alike;
only the words change, from the CLI's flags to the option as an SB3 user wrote it:
"PrioritizedReplayBuffer: per.alpha must be >= 0, got -1".
"""

from __future__ import annotations

import dataclasses
import difflib
import re
from collections.abc import Iterable
from typing import Any

from ermrl.core.config import RunConfig
from ermrl.core.errors import ConfigError
from ermrl.training import kinds

# RunConfig's names for the options ermrl.sb3 spells otherwise (the rest are spelt alike).
RUN_FIELD = {"total_timesteps": "total_steps", "n_steps": "n_step"}
BUFFER_OPTIONS = ("total_timesteps", "seed", "n_steps", "gamma")  # every buffer's, besides its group
SB3_NAME = {v: k for k, v in RUN_FIELD.items()}


class OptionError(ConfigError, ValueError):
    """A bad option of an ermrl.sb3 buffer or algorithm: an ermrl ConfigError, and a ValueError
    like SB3's own refusals."""


def unknown(owner: str, given: Iterable[str], valid: Iterable[str], what: str = "option",
            takes: str | None = None, nested: dict[str, str] | None = None) -> None:
    """Refuse the names in `given` not in `valid`, each with the closest valid one (or the
    closest of `nested`: a name that belongs inside an option, shown as its value says);
    `takes` says what it does take (default: `valid`, in its order)."""
    valid = list(valid)
    bad = sorted(set(given) - set(valid))
    if not bad:
        return
    shown = {**{v: v for v in valid}, **(nested or {})}
    named = []
    for b in bad:
        close = difflib.get_close_matches(b, list(shown), n=1)
        named.append(f"{b} (did you mean {shown[close[0]]}?)" if close else b)
    raise OptionError(f"{owner} has no {what} {', '.join(named)}; "
                      f"it takes {takes or ', '.join(valid)}")


def config_of(owner: str, option: str, cls: type, value: Any) -> Any:
    """A settings group from itself, a dict of its fields, or None (the defaults)."""
    if value is None:
        return cls()
    if isinstance(value, cls):
        return value
    if isinstance(value, dict):
        unknown(f"{owner}: {option} ({_a(cls.__name__)})", value,
                [f.name for f in dataclasses.fields(cls)], "field")
        return cls(**value)
    raise OptionError(f"{owner}: {option} must be {_a(cls.__name__)} or a dict of its fields, "
                      f"got {value!r}")


def _a(name: str) -> str:
    return f"{'an' if name[0] in 'AEIOU' else 'a'} {name}"


def _sb3_words(owner: str, message: str) -> str:
    """'--per.weight-norm must be ...' -> 'per.weight_norm must be ...'; '--replay cer' is the
    buffer that asks."""
    message = re.sub(r"--replay \w+", "this buffer", message)

    def name(m: re.Match) -> str:
        flag = m[1].replace("-", "_")
        return SB3_NAME.get(flag, flag)

    return f"{owner}: " + re.sub(r"--([a-z][\w.-]*)", name, message)


def check_like_cli(owner: str, config: type[RunConfig] = RunConfig, **options: Any) -> None:
    """Refuse `options` (RunConfig's field names, unset ones left at its defaults) with the
    checks `ermrl train` applies to its flags, in one line naming the option and its value.
    `config`: the class of a config with a plugin's settings group (plugins.load)."""
    fields = {RUN_FIELD.get(k, k): v for k, v in options.items() if v is not None}
    # A buffer takes key flags from anyone here (AN2N's algorithms, or an env wrapper; an
    # unflagged ERM buffer warns), so the CLI's "erm needs --explore an2n" must not fire.
    fields.setdefault("explore", "an2n")
    try:
        kinds.validate(config(**fields))
    except ConfigError as e:
        raise OptionError(_sb3_words(owner, str(e))) from None


def buffer_settings(owner: str, kind: str, group: tuple[str, type] | None,
                    defaults: dict[str, Any], options: dict[str, Any],
                    batch_size: int | None, config_class: type[RunConfig] = RunConfig,
                    ) -> dict[str, Any]:
    """A buffer's own options (`replay_buffer_kwargs` less SB3's): unknown names, then the
    checks of RunConfig with replay=`kind`; returns its settings group, built. `batch_size` is
    the algorithm's (None where unknown), for the checks that involve it (CER's)."""
    given = {k: v for k, v in options.items() if v is not None}
    inside = {} if group is None else {
        f.name: f"{group[0]}=dict({f.name}=...)" for f in dataclasses.fields(group[1])}
    unknown(owner, options, [*([group[0]] if group else []), *BUFFER_OPTIONS],
            takes=None if group else f"{', '.join(BUFFER_OPTIONS)} (and SB3's buffer arguments)",
            nested=inside)
    settings = {}
    if group is not None:
        option, config = group
        value = given.get(option)
        if value is None or isinstance(value, dict):
            value = {**defaults, **(value or {})}
        settings[option] = config_of(owner, option, config, value)
    # 'learn': T is learn()'s, told by ermrl.sb3.schedule.LearnSchedule, so nothing to check yet
    total = None if given.get("total_timesteps") == "learn" else given.get("total_timesteps")
    check_like_cli(owner, config_class, replay=kind, batch_size=batch_size, total_timesteps=total,
                   seed=given.get("seed"), n_steps=given.get("n_steps"),
                   gamma=given.get("gamma"), **settings)
    return settings


def n_step_gamma(owner: str, n_steps: int, gamma: float | None, algorithm: Any) -> float:
    """The discount of a buffer's n-step sums: its own, else the building algorithm's, else
    SB3's 0.99. The algorithm bootstraps with the buffer's gamma^n', so a buffer's gamma that is
    not the algorithm's would mix two discounts in one target: refused."""
    theirs = getattr(algorithm, "gamma", None)
    if n_steps > 1 and gamma is not None and theirs is not None and gamma != theirs:
        raise OptionError(f"{owner}: gamma={gamma} is not {type(algorithm).__name__}'s "
                          f"gamma={theirs}; leave it out (the algorithm's is taken)")
    return gamma if gamma is not None else theirs if theirs is not None else 0.99
