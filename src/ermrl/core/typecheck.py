"""Type checks for configs built in Python, where no CLI parser stands guard: a string where a
number belongs is refused with the flag's name. Stdlib only, like config.py.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from typing import Any, Literal

from ermrl.core.errors import ConfigError


def _type_ok(value: Any, hint: Any) -> bool:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any:
        return True
    if origin is Literal:
        return value in args
    if origin in (typing.Union, types.UnionType):
        return any(_type_ok(value, a) for a in args)
    if origin is tuple:
        return isinstance(value, tuple) and all(_type_ok(v, args[0]) for v in value)
    if hint is type(None):
        return value is None
    if hint is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, hint)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """A dataclass's resolved annotations, once per class: resolving evaluates every string
    annotation of the class (`from __future__ import annotations`); done once per field, it was
    nearly all the time of checking a config, and a 140-run grid took seconds to expand."""
    return typing.get_type_hints(cls)


def check_types(obj: Any, prefix: str = "") -> None:
    """The Python API gets no parsing: a string where a number belongs is refused here too."""
    hints = _hints(obj.__class__)
    for f in dataclasses.fields(obj):
        value, hint = getattr(obj, f.name), hints[f.name]
        if dataclasses.is_dataclass(value):
            check_types(value, f"{prefix}{f.name}.")
        elif not _type_ok(value, hint):
            name = f"{prefix}{f.name}".replace("_", "-")
            raise ConfigError(f"--{name} must be {_describe(hint)}, got {value!r}")


def _describe(hint: Any) -> str:
    if typing.get_origin(hint) is Literal:
        return "one of " + ", ".join(map(str, typing.get_args(hint)))
    text = str(hint).replace("typing.", "").replace("NoneType", "None")
    return text.replace("<class '", "").replace("'>", "")
