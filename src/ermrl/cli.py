"""`ermrl train | resume | evaluate | sweep | report`: dispatch only. Flags come from the config
dataclasses via tyro.

Every user error ends as one line on stderr (`ermrl <cmd>: error: ...`) and exit code 2.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import sys
import textwrap
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Literal, TypeVar

import tyro

from ermrl import __version__
from ermrl.core.errors import ErmrlError, WriteError
from ermrl.core.folder import Folder

T = TypeVar("T")

USAGE = """usage: ermrl <command> [options]

commands:
  train      train one run (DDPG, TD3 or SAC; --erm for the paper's method)
  resume     continue a stopped or killed run from its last checkpoint, exactly
  evaluate   re-evaluate the saved policy of a run folder
  sweep      run a grid of runs (--preset quick|paper or --file GRID.toml), locally or on Ray
  report     tables, confidence intervals, curves and report.html from a folder of runs

'ermrl <command> --help' lists every option of a command."""


class UsageError(ErmrlError):
    pass


RULE = set("─-━═╭╮╰╯+ ")


def _tyro_message(text: str) -> str:
    """The first paragraph inside tyro's error box, as one line. The box comes with Unicode
    borders and its title in the top edge, or (no terminal) with no borders, the title on a line
    of its own above a rule; the title ('Invalid choice') is dropped either way."""
    lines: list[str] = []
    rows = [r.strip().strip("│|╭╮╰╯+").strip() for r in text.splitlines()]
    rows = [r for r in rows if r]
    for i, line in enumerate(rows):
        if set(line) <= RULE:  # a rule: the box's edge or the line under the first paragraph
            if i == 1:  # under a title of its own
                lines = []
                continue
            if lines:
                break
            continue
        if not lines and (line[0] in "─-" or line.rstrip("─-") != line):  # the box's title
            continue
        if line.startswith("For full helptext"):
            break
        lines.append(line)
    return " ".join(lines) or "invalid arguments"


def _help_joins_wrapped_lines() -> None:
    """A field docstring wrapped over several source lines reads as one paragraph in --help.

    tyro 1.0 joins a docstring's lines before it dedents them, and it keeps the break before any
    line that does not start with a letter: every indented continuation line. So it is handed the
    lines dedented. (tyro's private module: if it moves, --help only shows the breaks again.)"""
    strings = getattr(getattr(tyro, "_strings", None), "remove_single_line_breaks", None)
    if strings is None or getattr(strings, "dedents", False):
        return

    def dedented(helptext: str) -> str:  # tyro's parameter name: it may be passed by name
        first, br, rest = helptext.partition("\n")
        return strings(first + br + textwrap.dedent(rest))

    dedented.dedents = True  # type: ignore[attr-defined]  # a mark on the function: patched once
    tyro._strings.remove_single_line_breaks = dedented


def parse(cls: Callable[..., T], args: Sequence[str], prog: str) -> T:
    _help_joins_wrapped_lines()
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            return tyro.cli(cls, args=list(args), prog=prog)
    except SystemExit as e:
        if e.code in (0, None):
            raise
        raise UsageError(f"{_tyro_message(err.getvalue())} (see '{prog} --help')") from None


def expand_shorthands(args: Sequence[str]) -> list[str]:
    """`--erm` is the paper's method: `--replay erm --explore an2n`."""
    out: list[str] = []
    for a in args:
        out += ["--replay", "erm", "--explore", "an2n"] if a == "--erm" else [a]
    return out


def named_kinds(args: Sequence[str]) -> dict[str, Any]:
    """The kinds a command line names by import path, as a config dict (plugins.load's)."""
    from ermrl.core.fields import is_import_path

    out: dict[str, Any] = {}
    for flag, keys in (("--algo", ("algo",)), ("--replay", ("replay",)),
                       ("--erm.within-buffer", ("erm", "within_buffer"))):
        for i, a in enumerate(args):
            head, eq, value = a.partition("=")
            if head.replace("_", "-") != flag:
                continue
            v = value if eq else (args[i + 1] if i + 1 < len(args) else "")
            if is_import_path(v):
                node = out
                for k in keys[:-1]:
                    node = node.setdefault(k, {})
                node[keys[-1]] = v
    return out


def cmd_train(args: Sequence[str]) -> int:
    from ermrl.core.config import RunConfig

    args = expand_shorthands(args)
    cls: type[RunConfig] = RunConfig
    if kinds := named_kinds(args):  # your own kinds bring their settings groups to the flags
        from ermrl.training import plugins

        cls = plugins.load(kinds, where="the command line")
    cfg = parse(cls, args, "ermrl train")
    from ermrl.training.loop import run

    return _done(run(cfg))


def _done(run_dir: Path) -> int:
    from ermrl.core import results

    rows = results.read_csv(run_dir / results.EVAL)
    n = len([k for k in rows[-1] if k.startswith("return_")])
    print(f"done: {run_dir}  final eval return {float(rows[-1]['mean_return']):.1f} "
          f"(mean of {n} episodes at step {rows[-1]['step']})")
    return 0


@dataclasses.dataclass(frozen=True)
class ResumeArgs:
    """Continue a stopped (SIGINT/SIGTERM), killed or crashed run from its last checkpoint; the
    result is the same, digit for digit, as if the run had never stopped."""

    run_dir: tyro.conf.Positional[Path]
    """The run folder."""
    cpu: int | Literal["auto"] | None = None
    """Hold the resumed run to this core, or 'auto' (see train's --cpu; the result does not
    change)."""
    allow_import: tuple[str, ...] = ()
    """Modules that the run's 'module:Class' env, or its algorithm or replay from someone's
    package ('package.module:NAME'), may import (their code runs): a run folder's config.json
    is not trusted, so nothing it names is imported without this."""


def cmd_resume(args: Sequence[str]) -> int:
    a = parse(ResumeArgs, args, "ermrl resume")
    from ermrl.training.loop import resume

    return _done(resume(a.run_dir, a.cpu, a.allow_import))


@dataclasses.dataclass(frozen=True)
class EvaluateArgs:
    """Re-evaluate the deterministic policy saved in a run folder (numpy only, no JAX), or film
    it with --video."""

    run_dir: tyro.conf.Positional[Path]
    """The run folder (holds config.json and policy.safetensors)."""
    episodes: int | None = None
    """Number of episodes (default 10; 1 with --video)."""
    seed: int = 1000
    """Seed of the evaluation env."""
    video: Path | None = None
    """Film the policy into this .mp4 or .gif (needs the 'video' extra; MuJoCo renders headless
    through EGL)."""
    seconds: float = 10.0
    """With --video: at most this many seconds of film, at the env's frame rate."""
    size: int = 480
    """With --video: frame width and height in pixels (MuJoCo envs)."""
    allow_import: tuple[str, ...] = ()
    """Modules that the run's 'module:Class' env may import (see resume's --allow-import)."""


def cmd_evaluate(args: Sequence[str]) -> int:
    from ermrl import load_policy
    from ermrl.core import results
    from ermrl.core.config import RANDOM
    from ermrl.core.fields import EPISODE_STEPS

    a = parse(EvaluateArgs, args, "ermrl evaluate")
    episodes = a.episodes if a.episodes is not None else (1 if a.video else 10)
    if episodes <= 0:
        raise UsageError(f"--episodes must be a positive integer, got {episodes}")
    if a.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {a.seed}")
    if a.seconds <= 0 or a.size < 16:
        raise UsageError(f"--seconds must be positive and --size at least 16, got {a.seconds} "
                         f"and {a.size}")
    config = results.read_config(a.run_dir)["config"]
    if config.get("algo") == RANDOM:
        raise UsageError(f"'{a.run_dir}' is a random-policy run: it has no trained policy")
    if not isinstance(config.get("env"), str) or not config["env"]:
        raise UsageError(f"'{a.run_dir / results.CONFIG}' names no env; it cannot be evaluated")
    from ermrl.training.envs import check_import

    check_import(config["env"], a.allow_import, f"'{a.run_dir / results.CONFIG}'")
    steps = config.get("max_episode_steps")
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int)
                              or not EPISODE_STEPS.ok(steps)):
        raise UsageError(f"'{a.run_dir / results.CONFIG}': max_episode_steps {steps!r} "
                         f"{EPISODE_STEPS.needs}; the run cannot be evaluated")
    if a.video is not None:
        from ermrl.training import video

        video.check_target(a.video)
        policy = load_policy(a.run_dir)
        images, fps = video.frames(config["env"], policy, episodes, a.seconds, a.seed,
                                   config.get("max_episode_steps"), a.size)
        video.write(Folder(a.video.parent), a.video.name, images, fps)  # the user's path
        print(f"{a.video}: {len(images)} frames at {fps:g} fps of {config['algo']} on "
              f"{config['env']}")
        return 0
    from ermrl.training.envs import make_env
    from ermrl.training.evaluate import episode_returns, evaluate

    policy = load_policy(a.run_dir)
    # The numpy policy acts in the env's own units, as a deployed policy would.
    env = make_env(config["env"], config.get("max_episode_steps"), rescale=False)
    env.reset(seed=a.seed)
    rets = episode_returns(evaluate(env, policy, episodes))
    print(f"{a.run_dir}: {config['algo']} on {config['env']}, {episodes} episodes: "
          f"return {rets.mean():.1f} ± {rets.std():.1f} (min {rets.min():.1f}, "
          f"max {rets.max():.1f})")
    return 0


def merge_repeated(args: Sequence[str], flag: str) -> list[str]:
    """`--set a=1 --set b=2` as `--set a=1 b=2`: tyro (argparse) would keep the last only."""
    out, values, seen, i = [], [], False, 0
    while i < len(args):
        if args[i] == flag or args[i].startswith(flag + "="):
            seen, head = True, args[i].partition("=")[2]
            values += [head] if head else []
            i += 1
            while i < len(args) and not args[i].startswith("--"):
                values.append(args[i])
                i += 1
        else:
            out.append(args[i])
            i += 1
    return [*out, flag, *values] if seen else out


def cmd_sweep(args: Sequence[str]) -> int:
    from ermrl.studies.sweep import SweepArgs, run_sweep

    return run_sweep(parse(SweepArgs, merge_repeated(args, "--set"), "ermrl sweep"))


def cmd_report(args: Sequence[str]) -> int:
    from ermrl.reports.report import ReportArgs
    from ermrl.reports.report_html import make_report

    return make_report(parse(ReportArgs, args, "ermrl report"))


COMMANDS: dict[str, Callable[[Sequence[str]], int]] = {
    "train": cmd_train, "resume": cmd_resume, "evaluate": cmd_evaluate, "sweep": cmd_sweep,
    "report": cmd_report}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        return 0 if argv else 2
    if argv[0] == "--version":
        print(f"ermrl {__version__}")
        return 0
    name, rest = argv[0], argv[1:]
    from ermrl.core.importpath import drop_implicit_cwd

    drop_implicit_cwd()
    if name in ("train", "resume", "evaluate", "sweep"):
        from ermrl.core.jitcache import compile_cache_defaults
        from ermrl.core.threads import single_thread_defaults

        single_thread_defaults()
        compile_cache_defaults()
    if name not in COMMANDS:
        print(f"ermrl: error: unknown command '{name}'; choose one of "
              f"{', '.join(COMMANDS)} (see 'ermrl --help')", file=sys.stderr)
        return 2
    try:
        return COMMANDS[name](rest)
    except ErmrlError as e:
        print(f"ermrl {name}: error: {e}", file=sys.stderr)
        return e.exit_code
    except BrokenPipeError:  # `ermrl sweep --dry-run | head`
        return 0
    except OSError as e:  # a write outside a run's loop (config.json, a manifest, a report)
        then = "free space or fix the folder, then run the same command again"
        print(f"ermrl {name}: error: {WriteError.of(e, then)}", file=sys.stderr)
        return WriteError.exit_code
    except KeyboardInterrupt:
        print(f"ermrl {name}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
