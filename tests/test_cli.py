"""End-to-end: `ermrl train` and `ermrl evaluate` as a user runs them, and every bad input."""

import csv
import dataclasses
import re
import subprocess
import sys
import typing
from pathlib import Path

import numpy as np
import pytest

from ermrl import load_policy
from ermrl.cli import main
from helpers import ermrl, snapshot

SMOKE = ["--total-steps", "300", "--warmup-steps", "100", "--eval-every", "150",
         "--eval-episodes", "1", "--hidden-sizes", "16", "16", "--log-every", "100"]


def test_train_then_evaluate_on_halfcheetah(tmp_path):
    out = tmp_path / "run"
    p = ermrl("train", "--algo", "td3", "--env", "HalfCheetah-v5", "--out", str(out), *SMOKE,
              cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "done:" in p.stdout
    for name in ("config.json", "eval.csv", "train.csv", "policy.safetensors", "DONE"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader((out / "eval.csv").open()))
    assert [int(r["step"]) for r in rows] == [0, 150, 300]
    assert {"step", "mean_return", "std_return", "return_0"} <= set(rows[0])
    train = list(csv.DictReader((out / "train.csv").open()))
    assert [int(r["step"]) for r in train] == [100, 200, 300]
    assert float(train[-1]["critic_loss"]) >= 0 and float(train[-1]["steps_per_sec"]) > 0
    # MuJoCo's settotalmass warning stays out of the user's way and out of the folder
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert "settotalmass" not in p.stderr
    p = ermrl("evaluate", str(out), "--episodes", "2", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "2 episodes: return" in p.stdout
    policy = load_policy(out)
    assert policy([0.0] * 17).shape == (6,)
    # deployment needs numpy alone: loading and calling the policy imports no JAX
    code = (f"import sys, ermrl; p = ermrl.load_policy({str(out)!r}); p([0.0] * 17); "
            "assert 'jax' not in sys.modules and 'flax' not in sys.modules")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def run_main(capsys, *args):
    code = main(list(args))
    err = capsys.readouterr().err
    return code, err


def good_run(tmp_path):
    out = tmp_path / "good"
    assert main(["train", "--env", "Pendulum-v1", "--out", str(out), *SMOKE,
                 "--no-progress"]) == 0
    return out


BAD = [
    (["--env", "NoSuchEnv-v0"], "unknown environment 'NoSuchEnv-v0'"),
    (["--env", "CartPole-v1"], "Discrete action space"),
    (["--env", "nosuchmodule:Thing"], "cannot import module 'nosuchmodule'"),
    (["--total-steps", "0"], "--total-steps must be a positive integer"),
    (["--total-steps", "-5"], "--total-steps must be a positive integer"),
    (["--batch-size", "0"], "--batch-size must be a positive integer"),
    (["--total-steps", "ten"], "Error parsing --total-steps"),
    (["--seed", "-1"], "--seed must be in [0, 2**63 - 1], got -1"),
    (["--seed", str(2**63)], f"--seed must be in [0, 2**63 - 1], got {2**63}"),
    (["--algo", "ppo"], "--algo must be one of ddpg, td3, sac, random or an import path"),
    (["--bogus-flag", "1"], "Unrecognized options: --bogus-flag"),
    (["--replay", "erm"], "erm needs --explore an2n"),
    (["--gamma", "1.5"], "--gamma must be in [0, 1]"),
    (["--n-step", "0"], "--n-step must be in [1, 100000], got 0"),
    (["--hidden-sizes", "0"], "--hidden-sizes needs one or more positive widths"),
    (["--eval-episodes", "0"], "--eval-episodes must be in [1, 10000], got 0"),
    (["--eval-episodes", str(10**12)], "--eval-episodes must be in [1, 10000]"),
    (["--batch-size", str(10**9)], "GiB: lower --batch-size or --hidden-sizes"),
    (["--checkpoint-every", "-1"], "--checkpoint-every must be >= 0"),
    (["--record-states", "-5"], "--record-states needs steps >= 0"),
    (["--algo", "random", "--erm"], "--algo random acts uniformly at random"),
    (["--an2n.target-fraction", "1.5"], "--an2n.target-fraction must be in (0, 1)"),
]


@pytest.mark.parametrize("args,message", BAD)
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, args, message):
    out = tmp_path / "run"
    code, err = run_main(capsys, "train", "--env", "Pendulum-v1", "--out", str(out), *args)
    assert code == 2
    assert message in err
    assert err.count("\n") == 1 and err.startswith("ermrl train: error:")
    assert not out.exists()


def test_existing_run_is_refused_and_left_untouched(tmp_path, capsys):
    out = good_run(tmp_path)
    before = snapshot(out)
    code, err = run_main(capsys, "train", "--env", "Pendulum-v1", "--out", str(out), *SMOKE)
    assert code == 2 and "already holds a run; pass --overwrite" in err
    assert snapshot(out) == before
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    code, err = run_main(capsys, "train", "--out", str(tmp_path / "other"), "--overwrite")
    assert code == 2 and "not empty and holds no ermrl run" in err
    assert (tmp_path / "other" / "notes.txt").read_text() == "mine"


def test_overwrite_replaces_a_run(tmp_path, capsys):
    out = good_run(tmp_path)
    assert main(["train", "--env", "Pendulum-v1", "--out", str(out), *SMOKE, "--overwrite",
                 "--seed", "3"]) == 0
    assert '"seed": 3' in (out / "config.json").read_text()


def test_evaluate_bad_inputs(tmp_path, capsys):
    code, err = run_main(capsys, "evaluate", str(tmp_path / "missing"))
    assert code == 2 and "not an ermrl run folder" in err
    out = good_run(tmp_path)
    (out / "policy.safetensors").write_bytes(b"\x00garbage")
    code, err = run_main(capsys, "evaluate", str(out))
    assert code == 2 and "not a readable ermrl policy" in err and err.count("\n") == 1
    code, err = run_main(capsys, "evaluate", str(out), "--episodes", "0")
    assert code == 2 and "--episodes must be a positive integer" in err
    code, err = run_main(capsys, "evaluate", str(out), "--seed", "-1")
    assert code == 2 and "--seed must be >= 0, got -1" in err and err.count("\n") == 1


def test_unknown_command_and_help(capsys):
    assert main(["fly"]) == 2
    assert "unknown command 'fly'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["train", "--help"])
    assert e.value.code == 0
    assert "--warmup-steps" in capsys.readouterr().out


def test_help_shows_each_option_as_one_paragraph():
    """tyro keeps a docstring's line break before any line that does not start with a letter, and
    (without ermrl's fix in cli.parse) before every indented continuation line: then --help
    breaks sentences where the source wrapped them."""
    import tyro._docstrings

    from ermrl import cli
    from ermrl.core.config import RunConfig
    from ermrl.reports.report import ReportArgs
    from ermrl.studies.sweep import SweepArgs

    cli._help_joins_wrapped_lines()
    todo, seen = [RunConfig, SweepArgs, ReportArgs, cli.ResumeArgs, cli.EvaluateArgs], 0
    while todo:
        cls = todo.pop()
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if dataclasses.is_dataclass(hints[f.name]):
                todo.append(hints[f.name])
                continue
            text = tyro._docstrings.get_field_docstring(cls, f.name, ())
            assert text and "\n" not in text, (cls.__name__, f.name, text)
            seen += 1
    assert seen > 80


def test_sweep_takes_every_set_flag_not_only_the_last(monkeypatch):
    import ermrl.studies.sweep
    from ermrl.cli import merge_repeated

    argv = ["--preset", "quick", "--set", "lr=-1", "seed=2", "--workers", "1", "--set=a=1",
            "--set", "b=2"]
    assert merge_repeated(argv, "--set") == ["--preset", "quick", "--workers", "1", "--set",
                                             "lr=-1", "seed=2", "a=1", "b=2"]
    assert merge_repeated(["--preset", "quick"], "--set") == ["--preset", "quick"]
    seen = []
    monkeypatch.setattr(ermrl.studies.sweep, "run_sweep", lambda a: seen.append(a) or 0)
    assert main(["sweep", *argv]) == 0
    assert seen[0].set == ("lr=-1", "seed=2", "a=1", "b=2") and seen[0].workers == 1


def test_real_process_prints_no_traceback(tmp_path):
    p = ermrl("train", "--env", "CartPole-v1", "--out", str(tmp_path / "x"))
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().count("\n") == 0


@pytest.mark.parametrize("env_id", ["custom_env:PointLine", "custom_env:PointLine-v0"])
def test_user_env_by_class_or_registering_module(tmp_path, env_id, monkeypatch):
    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    out = tmp_path / "run"
    assert main(["train", "--env", env_id, "--out", str(out), *SMOKE, "--no-progress",
                 "--max-episode-steps", "50"]) == 0
    policy = load_policy(out)
    a = policy(np.zeros((64, 2), np.float32))
    assert a.shape == (64, 1) and a.min() >= 0.0 and a.max() <= 2.0  # the env's own [0, 2]


@pytest.mark.parametrize("kw, message", [
    ({"total_steps": "1000"}, "--total-steps must be int, got '1000'"),
    ({"hidden_sizes": [64, 64]}, "--hidden-sizes must be tuple[int, ...], got [64, 64]"),
    ({"algo": "ppo"}, "--algo must be one of ddpg, td3, sac, random or an import path "
                      "'package.module:NAME' (docs/extending.md), got 'ppo'"),
])
def test_python_api_refuses_wrong_types_before_writing(tmp_path, kw, message):
    import ermrl
    from ermrl.core.config import RunConfig
    from ermrl.core.errors import ConfigError

    with pytest.raises(ConfigError, match=re.escape(message)):
        ermrl.train(RunConfig(env="Pendulum-v1", out=tmp_path / "run", **kw))
    assert not (tmp_path / "run").exists()
