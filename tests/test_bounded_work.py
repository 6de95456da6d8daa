"""Bounded work on input someone else made or mistyped (issue 43): a FIFO or a device where a
run folder's file should be, a grid of millions of runs, TOML and --set nested past reason, an
n-step window or an episode length no run needs, more workers than cores. Each is a one-line
refusal (or a damaged run the report lists), quickly, with nothing written."""

import os
import subprocess
import sys

import pytest

from ermrl.core import reading
from ermrl.core.damage import damage
from ermrl.core.errors import ConfigError, RunDirError
from ermrl.studies.grids import MAX_RUNS, count_runs, expand, load_grid, parse_grid
from helpers import ermrl, snapshot
from test_report import edit_config, fake_run


def test_only_regular_files_are_read(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    (tmp_path / "zero").symlink_to("/dev/zero")
    for p in (fifo, tmp_path / "zero", tmp_path / "missing", tmp_path):
        assert reading.regular_size(p) is None
        with pytest.raises(RunDirError, match="is not a regular file"):
            reading.read_bytes(p)
    big = tmp_path / "big"
    big.write_bytes(b"x" * 101)
    with pytest.raises(RunDirError, match="more than"):
        reading.read_bytes(big, limit=100)


def test_a_report_over_a_fifo_and_a_device_lists_them_damaged(tmp_path):
    root = tmp_path / "runs"
    for s, kind in enumerate(("fifo", "zero", "ok")):
        name = fake_run(root, "td3", "base", "Hopper-v5", s, [0.0, 1.0])
        if kind == "fifo":
            (root / name / "config.json").unlink()
            os.mkfifo(root / name / "config.json")
        elif kind == "zero":
            (root / name / "eval.csv").unlink()
            (root / name / "eval.csv").symlink_to("/dev/zero")
    assert damage(root / "td3-base-Hopper-v5-s0").startswith("config.json is not a plain file")
    assert damage(root / "td3-base-Hopper-v5-s1") == "eval.csv is not a plain file"
    r = subprocess.run([sys.executable, "-m", "ermrl.cli", "report", str(root), "--reps", "100"],
                       capture_output=True, text=True, timeout=120)  # before: waited forever
    assert r.returncode == 0, r.stderr
    assert "3 runs done" not in r.stdout and "2 damaged" in r.stdout


def test_a_grid_of_millions_of_runs_is_refused_before_it_is_expanded(tmp_path):
    grid = parse_grid({"algos": ["td3"], "envs": ["Hopper-v5"], "seeds": list(range(10**6))})
    assert count_runs(grid) == 10**6 > MAX_RUNS
    with pytest.raises(ConfigError, match="expands to 1,000,000 runs, more than --max-runs"):
        expand(grid, tmp_path / "out")
    assert len(expand(parse_grid({"algos": ["td3"], "envs": ["Hopper-v5"], "seeds": [0, 1]}),
                      tmp_path / "o", max_runs=2)) == 2


def test_nesting_past_reason_is_one_line(tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text('algos = ["td3"]\nenvs = ["Hopper-v5"]\nx = ' + "[" * 100_000
                    + "]" * 100_000 + "\n")
    with pytest.raises(ConfigError, match="nests its arrays or tables too deep"):
        load_grid(None, deep)
    out = tmp_path / "out"
    r = ermrl("sweep", "--preset", "quick", "--out", str(out), "--dry-run",
              "--set", "a." * 5000 + "b=1")
    assert r.returncode == 2 and "is no setting" in r.stderr and len(r.stderr.splitlines()) == 1
    r = ermrl("sweep", "--preset", "quick", "--out", str(out), "--dry-run",
              "--set", "total_steps=" + "[" * 10_000 + "]" * 10_000)
    assert r.returncode == 2 and "nests too deep" in r.stderr
    assert not out.exists()


@pytest.mark.parametrize("flags, says", [
    (["--n-step", str(10**9)], "--n-step must be in [1, 100000]"),
    (["--max-episode-steps", str(10**18)], "--max-episode-steps must be in [1, 10000000]"),
])
def test_work_without_end_is_refused(tmp_path, flags, says):
    out = tmp_path / "run"
    r = ermrl("train", "--algo", "td3", "--env", "Pendulum-v1", "--out", str(out), *flags)
    assert r.returncode == 2 and says in r.stderr, r.stderr
    assert not out.exists()


def test_evaluate_refuses_an_episode_without_end(tmp_path):
    name = fake_run(tmp_path, "td3", "base", "Pendulum-v1", 0, [0.0, 1.0])
    edit_config(tmp_path / name, lambda info: info["config"].update(max_episode_steps=10**18))
    before = snapshot(tmp_path / name)
    r = ermrl("evaluate", str(tmp_path / name))
    assert r.returncode == 2 and "max_episode_steps 1000000000000000000 must be in" in r.stderr
    assert snapshot(tmp_path / name) == before


def test_more_workers_than_cores_needs_to_be_asked_for(tmp_path):
    grid = tmp_path / "g.toml"
    grid.write_text('algos = []\nenvs = ["Pendulum-v1"]\nrandom = true\nseeds = [0]\n')
    r = ermrl("sweep", "--file", str(grid), "--out", str(tmp_path / "o"), "--workers", "10000")
    assert r.returncode == 2 and "--workers 10000 is more than the" in r.stderr
    assert "--oversubscribe" in r.stderr and not (tmp_path / "o").exists()
    r = ermrl("sweep", "--file", str(grid), "--out", str(tmp_path / "o"), "--workers", "10000",
              "--oversubscribe", "--dry-run")
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("env", ["Hopper\0-v5", "x" * 300, "two\nlines"])
def test_an_env_id_no_file_system_takes_is_refused_before_anything_is_written(tmp_path, env):
    # before: a NUL failed after sweep.json was written, 300 characters as rc 4 "File name too
    # long"; now the grid is refused before anything is made
    out = tmp_path / "o"
    with pytest.raises(ConfigError, match="env must be 1-200 printable characters"):
        expand(parse_grid({"algos": ["td3"], "envs": [env]}), out)
    if "\0" not in env:  # the command line cannot carry a NUL
        r = ermrl("train", "--algo", "td3", "--env", env, "--out", str(out))
        assert r.returncode == 2 and "--env must be 1-200 printable characters" in r.stderr
    assert not out.exists()


def test_a_tampered_sweep_manifest_is_one_line(tmp_path):
    fake_run(tmp_path, "td3", "base", "Hopper-v5", 0, [0.0, 1.0])
    (tmp_path / "sweep.json").write_text('{"format": 1, "runs": {"x": {"algo": 5}}}')
    r = ermrl("report", str(tmp_path), "--reps", "100")
    assert r.returncode == 2 and "is not a sweep's manifest (its entry for 'x'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "report").exists()


def test_a_folder_of_only_damaged_runs_is_a_report_of_their_reasons(tmp_path):
    # before: a traceback (KeyError 'mean') after half a report was written
    for i, (key, value) in enumerate([("seed", "abc"), ("algo", 5), ("total_steps", 10**400)]):
        name = fake_run(tmp_path, "td3", "base", f"E{i}-v0", 0, [0.0, 1.0], done=False)
        edit_config(tmp_path / name, lambda info, k=key, v=value: info["config"].update({k: v}))
    r = ermrl("report", str(tmp_path), "--reps", "100")
    assert r.returncode == 0, r.stderr
    assert "3 damaged" in r.stdout and "seed is not an integer" in r.stdout
    assert "algo is not a text" in (tmp_path / "report" / "report.md").read_text()


def test_garbled_recorded_states_leave_the_figure_out_in_one_line_each(tmp_path, capsys):
    """states/step_x.npz is nobody's stage; a stage that is not record_states' arrays (text, a
    pickle, arrays of the wrong shape) is one line on stderr, and the report is made."""
    import numpy as np

    from ermrl.reports.report import ReportArgs
    from ermrl.reports.report_html import make_report

    name = fake_run(tmp_path / "runs", "ddpg", "base", "Hopper-v5", 0, [0.0, 1.0])
    states = tmp_path / "runs" / name / "states"
    states.mkdir()
    (states / "step_x.npz").write_text("nobody's")
    (states / "step_0.npz").write_text("junk")
    np.savez(states / "step_300.npz", step=np.int64(300), states=np.zeros(3), q=np.zeros(4))
    assert make_report(ReportArgs(tmp_path / "runs", reps=100)) == 0
    err = capsys.readouterr().err
    assert f"left out {states / 'step_0.npz'}: unreadable" in err
    assert f"left out {states / 'step_300.npz'}: not the arrays record_states writes" in err
    assert "fig1_states" not in (tmp_path / "runs" / "report" / "report.md").read_text()


def test_evaluate_on_a_config_without_an_env_is_one_line(tmp_path):
    name = fake_run(tmp_path, "td3", "base", "Pendulum-v1", 0, [0.0, 1.0])
    edit_config(tmp_path / name, lambda info: info["config"].pop("env"))
    before = snapshot(tmp_path)
    r = ermrl("evaluate", str(tmp_path / name))
    assert r.returncode == 2 and "names no env; it cannot be evaluated" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and snapshot(tmp_path) == before
