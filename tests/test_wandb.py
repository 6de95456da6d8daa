"""Weights & Biases tracking, offline only (WANDB_MODE=offline), read back from W&B's own files:
a sweep's runs grouped, a killed and resumed run one W&B run with every step once, training the
same with and without tracking, and a missing or failing W&B one line that stops nothing."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ermrl.core import results
from ermrl.training import checkpoint, loop
from helpers import tiny, without_speed

wandb = pytest.importorskip("wandb")
from ermrl.training.wandb_log import history  # noqa: E402 - after the skip: W&B's protobufs
from wandb_offline import runs  # noqa: E402

EXE = str(Path(sys.executable).with_name("ermrl"))
GRID = ('algos = ["td3"]\nvariants = ["base", "erm"]\nenvs = ["Pendulum-v1"]\nseeds = [0]\n'
        '[track]\nwandb = true\nproject = "erm-test"\n'
        "[overrides]\ntotal_steps = 1000\nwarmup_steps = 200\neval_every = 400\n"
        "eval_episodes = 1\nhidden_sizes = [16, 16]\ncheckpoint_every = 200\nlog_every = 5\n")


def logged_steps(run: dict, section: str) -> list[int]:
    return [h["_step"] for h in run["history"] if any(k.startswith(section + "/") for k in h)]


@pytest.fixture
def offline(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path))
    monkeypatch.setenv("WANDB_SILENT", "true")
    wandb.teardown()  # W&B keeps its settings (WANDB_DIR among them) per process: read anew
    yield tmp_path / "wandb"
    wandb.teardown()


def test_a_tracked_sweep_with_a_killed_run_reads_back_each_step_once(tmp_path, offline):
    (tmp_path / "t1.toml").write_text(GRID)
    out = tmp_path / "runs"
    sweep = subprocess.Popen([EXE, "sweep", "--file", str(tmp_path / "t1.toml"), "--out",
                              str(out), "--workers", "2"], stdout=subprocess.PIPE, text=True)
    first, log = out / "td3-base-Pendulum-v1-s0", out / "_sweep" / "td3-base-Pendulum-v1-s0.log"
    t0 = time.time()
    while not ((first / results.TRAIN).is_file()
               and "\n400," in (first / results.TRAIN).read_text()):
        assert sweep.poll() is None and time.time() - t0 < 300
        time.sleep(0.01)
    assert (first / checkpoint.FILENAME).is_file()
    os.kill(int(log.read_text().split()[2]), signal.SIGKILL)  # the worker: 'worker pid N ...'
    stdout, _ = sweep.communicate(timeout=300)
    assert sweep.returncode == 0 and "retrying td3-base-Pendulum-v1-s0" in stdout, stdout
    got = runs(offline)
    assert len(got) == 2, got.keys()  # one W&B run per variant and seed
    for name, run in ((p.name, got[json.loads((out / p.name / "wandb.json").read_text())["id"]])
                      for p in (first, out / "td3-erm-Pendulum-v1-s0")):
        assert run["name"] == name and run["group"] == "t1" and run["project"] == "erm-test"
        assert run["job_type"] == name.rsplit("-Pendulum", 1)[0]
        train = [int(r["step"]) for r in results.read_csv(out / name / results.TRAIN)]
        evals = [int(r["step"]) for r in results.read_csv(out / name / results.EVAL)]
        assert logged_steps(run, "train") == train and logged_steps(run, "eval") == evals
    # two sessions of one W&B run: W&B had written part of the killed one's rows (read from its
    # log by the resume), lost the rest with its buffer (sent again by the resume), none twice
    killed = json.loads((first / "wandb.json").read_text())["id"]
    sessions = sorted(offline.glob(f"offline-run-*-{killed}/run-{killed}.wandb"))
    assert len(sessions) == 2 and 0 < len(history(sessions[0])) < len(train)


def test_training_is_the_same_with_and_without_tracking(tmp_path, offline):
    kw = dict(algo="td3", env="Pendulum-v1", replay="erm", explore="an2n", total_steps=400)
    tracked = loop.run(tiny(tmp_path / "tracked", track="wandb", **kw))
    plain = loop.run(tiny(tmp_path / "plain", **kw))
    assert (plain / results.EVAL).read_bytes() == (tracked / results.EVAL).read_bytes()
    assert without_speed(plain / results.TRAIN) == without_speed(tracked / results.TRAIN)
    (run,) = runs(offline).values()
    assert run["config"]["replay"] == "erm" and "train/key_fraction_batch" in run["history"][-1]


@pytest.mark.parametrize("theirs", [{"entity": "alice", "project": "theirs", "user": "alice"},
                                    {"entity": "", "project": "ermrl", "user": "not-you"}])
def test_a_folder_from_elsewhere_starts_a_new_linked_run(tmp_path, offline, theirs):
    """Another entity and project, or offline (no entity) the same project by another user."""
    cfg = tiny(tmp_path / "run", algo="td3", env="Pendulum-v1", total_steps=400,
               track="wandb")
    run_dir = cfg.run_dir()
    run_dir.mkdir()
    (run_dir / "wandb.json").write_text(json.dumps(
        {"id": "theirs01", **theirs, "logged": {"train": 10**9}, "open": False}))
    from ermrl.training.wandb_tracker import WandB

    tracker = WandB(cfg, run_dir, wandb)
    tracker.log("train", {"step": 100, "critic_loss": 1.5}, 100)  # not dropped: their steps
    tracker.close()
    (ours,) = runs(offline).values()
    assert ours["config"]["continues_wandb_run"] == "theirs01" and ours["name"] == cfg.name
    assert logged_steps(ours, "train") == [100]
    assert json.loads((run_dir / "wandb.json").read_text())["id"] != "theirs01"


@pytest.mark.parametrize("broken", ["missing", "failing"])
def test_a_missing_or_failing_wandb_is_one_line_and_training_goes_on(tmp_path, offline, capsys,
                                                                       monkeypatch, broken):
    if broken == "missing":
        monkeypatch.setitem(sys.modules, "wandb", None)  # import wandb raises ImportError
    else:
        def fail(*a, **k):
            raise ConnectionError("no route to api.wandb.ai")
        monkeypatch.setattr(wandb, "init", fail)
    cfg = tiny(tmp_path / "run", algo="td3", env="Pendulum-v1", total_steps=400,
               track="wandb")
    assert results.is_done(loop.run(cfg))
    (line,) = [x for x in capsys.readouterr().err.splitlines() if "W&B" in x]
    assert line.endswith("training goes on without it")
    assert ("wandb extra" if broken == "missing" else "no route to api.wandb.ai") in line


def test_a_grids_track_table_is_every_runs_tracking(tmp_path):
    from ermrl.core.errors import ConfigError
    from ermrl.studies.grids import expand, parse_grid

    raw = {"algos": ["td3"], "envs": ["Pendulum-v1"], "track": {"wandb": True, "project": "p"}}
    (cfg,) = expand(parse_grid(raw, name="table1"), tmp_path)
    assert cfg.track == "wandb" and (cfg.wandb.project, cfg.wandb.group) == ("p", "table1")
    both = {**raw, "overrides": {"wandb": {"entity": "team", "project": "mine"}}}
    (cfg,) = expand(parse_grid(both, name="table1"), tmp_path)
    assert (cfg.wandb.entity, cfg.wandb.project) == ("team", "p")  # [track] has the last word
    with pytest.raises(ConfigError, match=r"\[track\] has no key projcet; it takes wandb"):
        parse_grid({**raw, "track": {"wandb": True, "projcet": "p"}})
