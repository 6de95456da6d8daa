"""RL Zoo (rl_zoo3) with ermrl's algorithms and the paper's hyperparameters (docs/sb3.md).

    python -m ermrl.sb3.zoo train --algo erm_td3 --env Hopper-v5
    python -m ermrl.sb3.zoo enjoy --algo erm_td3 --env Hopper-v5 -f logs --no-render
    python -m ermrl.sb3.zoo hyperparams        # the shipped files, for --conf-file

`train` and `enjoy` are the zoo's own, with every zoo option; this module only adds ermrl's
algorithms to `rl_zoo3.ALGOS` (the registry both commands choose `--algo` from), points
`--conf-file` at the file shipped here for an ermrl algorithm when none is given (the zoo would
look for one inside rl_zoo3), and lets `enjoy` read a run whose hyperparameter file gave
`replay_buffer_class` as a class rather than a string.

Stock zoo algorithms take ermrl's buffers without this module (`--algo td3 --conf-file
"$(python -m ermrl.sb3.zoo hyperparams td3_ere)"` works under `python -m rl_zoo3.train` too).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

from ermrl.sb3 import ERMDDPG, ERMSAC, ERMTD3, PERDDPG, PERSAC, PERTD3

ALGOS: dict[str, type[BaseAlgorithm]] = {"erm_td3": ERMTD3, "erm_sac": ERMSAC, "erm_ddpg": ERMDDPG,
         "per_td3": PERTD3, "per_sac": PERSAC, "per_ddpg": PERDDPG}
HYPERPARAMS = Path(__file__).parent / "hyperparams"


def register() -> None:
    """Adds ermrl's algorithms to the zoo's registry (train's and enjoy's `--algo`).

    rl_zoo3 is imported here, not with this module: importing it replaces gymnasium's TimeLimit
    for the whole process (rl_zoo3.gym_patches), which `hyperparams` has no need of."""
    try:
        import rl_zoo3
    except ImportError as e:  # pragma: no cover - the zoo is not installed
        raise ImportError(f"ermrl.sb3.zoo needs RL Zoo: pip install 'ermrl[zoo]' ({e})") from None
    rl_zoo3.ALGOS.update(ALGOS)


def hyperparams_file(name: str) -> Path:
    """A shipped hyperparameter file by its name (`erm_td3`, `td3_ere`, ...)."""
    path = HYPERPARAMS / f"{name}.yml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in HYPERPARAMS.glob("*.yml")))
        raise SystemExit(f"no hyperparameter file {name!r} in ermrl.sb3; there are {known}")
    return path


def with_default_conf(argv: list[str]) -> list[str]:
    """argv, plus `--conf-file <ermrl's file>` for an ermrl algorithm named without one."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--algo")
    parser.add_argument("-conf", "--conf-file")
    known, _ = parser.parse_known_args(argv)
    if known.algo in ALGOS and known.conf_file is None:
        return [*argv, "--conf-file", str(hyperparams_file(known.algo))]
    return argv


def _readable_buffer_class(get_saved_hyperparams: Any) -> Any:
    """get_saved_hyperparams, with a class in replay_buffer_class given back as its dotted name.

    A hyperparameter file that gives the class object (Python files can) has it saved in
    config.yml as `!!python/name:...`, and the zoo's enjoy then tests `"HerReplayBuffer" in`
    it, a test on a string: TypeError: argument of type 'ABCMeta' is not iterable. enjoy needs
    nothing else of it (the model's zip holds the buffer's class), so the name is enough."""

    def read(*args: Any, **kwargs: Any) -> tuple[dict[str, Any], str | None]:
        hyperparams, stats_path = get_saved_hyperparams(*args, **kwargs)
        cls = hyperparams.get("replay_buffer_class")
        if isinstance(cls, type):
            hyperparams["replay_buffer_class"] = f"{cls.__module__}.{cls.__qualname__}"
        return hyperparams, stats_path

    return read


def train(argv: Sequence[str]) -> None:
    register()
    import rl_zoo3.train  # the zoo's train reads sys.argv

    sys.argv = ["python -m ermrl.sb3.zoo train", *with_default_conf(list(argv))]
    rl_zoo3.train.train()


def enjoy(argv: Sequence[str]) -> None:
    register()
    import rl_zoo3.enjoy

    sys.argv = ["python -m ermrl.sb3.zoo enjoy", *argv]
    original = rl_zoo3.enjoy.get_saved_hyperparams
    rl_zoo3.enjoy.get_saved_hyperparams = _readable_buffer_class(original)
    try:
        rl_zoo3.enjoy.enjoy()
    finally:
        rl_zoo3.enjoy.get_saved_hyperparams = original


def main(argv: Sequence[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = ("train", "enjoy", "hyperparams")
    if not argv or argv[0] not in commands:
        raise SystemExit(f"usage: python -m ermrl.sb3.zoo {{{','.join(commands)}}} [RL Zoo's "
                         "options]; 'train -h' and 'enjoy -h' list the zoo's")
    command, rest = argv[0], argv[1:]
    if command == "hyperparams":
        for name in rest or sorted(p.stem for p in HYPERPARAMS.glob("*.yml")):
            print(hyperparams_file(name))
    else:
        (train if command == "train" else enjoy)(rest)


if __name__ == "__main__":
    main()
