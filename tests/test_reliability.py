"""Reliability: exact resume after SIGKILL or SIGTERM, damaged checkpoints refused, one writer
per run, non-finite training stopped, killed sweeps completed."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ermrl.cli import main
from ermrl.core import results
from ermrl.core.config import CERConfig, EREConfig
from ermrl.training import checkpoint, loop
from helpers import ermrl, snapshot, tiny, without_speed

TESTS = Path(__file__).parent
EXE = str(Path(sys.executable).with_name("ermrl"))
# Short real runs with ERM on, so that both buffers, the dilemma memory and the gate are in the
# checkpoint; Pendulum's 200-step episodes give a checkpoint boundary every 200 steps.
RUN = ["--env", "Pendulum-v1", "--erm", "--total-steps", "1800", "--warmup-steps", "300",
       "--eval-every", "400", "--eval-episodes", "2", "--hidden-sizes", "32", "32",
       "--checkpoint-every", "300", "--log-every", "200", "--no-progress"]


def wait_for(path: Path, proc: subprocess.Popen, timeout: float = 300) -> None:
    t0 = time.time()
    while not path.exists():
        assert proc.poll() is None, "the run ended before it wrote a checkpoint"
        assert time.time() - t0 < timeout
        time.sleep(0.05)


def wait_for_row(path: Path, proc: subprocess.Popen, step: int, timeout: float = 300) -> None:
    t0 = time.time()
    while not (path.exists() and any(line.split(",")[0] == str(step)
                                     for line in path.read_text().splitlines())):
        assert proc.poll() is None, f"the run ended before it logged step {step}"
        assert time.time() - t0 < timeout
        time.sleep(0.01)


@pytest.mark.parametrize("algo, sig", [("td3", signal.SIGKILL), ("sac", signal.SIGTERM)])
def test_killed_run_resumes_to_the_same_eval_csv_digit_for_digit(tmp_path, algo, sig):
    ref, cut = tmp_path / "ref", tmp_path / "cut"
    args = ["train", "--algo", algo, *RUN]
    proc = subprocess.Popen([EXE, *args, "--out", str(cut)], stderr=subprocess.PIPE, text=True)
    wait_for(cut / checkpoint.FILENAME, proc)
    # An arbitrary moment between two checkpoints, early enough that the run cannot finish
    # first however fast the machine: after the train.csv row of step 800 (of 1800).
    wait_for_row(cut / results.TRAIN, proc, 800)
    time.sleep(np.random.default_rng(int(sig)).uniform(0.0, 0.2))
    assert proc.poll() is None, "the run finished before it could be killed"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    if sig == signal.SIGKILL:
        assert proc.returncode == -9
    else:  # SIGTERM: a checkpoint at the next episode boundary, then a clean stop
        assert proc.returncode == 128 + signal.SIGTERM
        assert "stopped by SIGTERM at step" in err and f"ermrl resume {cut}" in err
    assert not results.is_done(cut)
    assert subprocess.run([EXE, *args, "--out", str(ref)], capture_output=True).returncode == 0
    r = ermrl("resume", str(cut))
    assert r.returncode == 0, r.stderr
    assert (cut / "eval.csv").read_bytes() == (ref / "eval.csv").read_bytes()
    assert without_speed(cut / "train.csv") == without_speed(ref / "train.csv")
    assert not (cut / checkpoint.FILENAME).exists() and not (cut / results.LOCK).exists()
    # config.json's usage: one session (the first up to its last checkpoint) and the resume's
    first, second = json.loads((cut / results.CONFIG).read_text())["usage"]
    assert first["from_step"] == 0 and first["to_step"] == second["from_step"] > 0
    assert second["to_step"] == 1800 and all(u["seconds"] > 0 and u["peak_rss_mib"] > 100
                                             for u in (first, second))


@pytest.mark.parametrize("replay", ["per", "ere", "cer"])
def test_baseline_replays_resume_digit_for_digit(tmp_path, replay):
    """Sum trees, ERE's phase counters and CER's base survive a checkpoint: resuming from the
    last checkpoint of a finished run rewrites its logs byte for byte."""
    cfg = tiny(tmp_path / replay, algo="td3", env="Pendulum-v1", replay=replay, total_steps=1300,
               checkpoint_every=500, keep_checkpoint=True, ere=EREConfig(c_min=100),
               cer=CERConfig(base="per"))
    resumes_alike(cfg, last_checkpoint="1000")


def resumes_alike(cfg, last_checkpoint: str) -> None:
    """Run `cfg` to the end keeping its last checkpoint, resume from that checkpoint, and hold
    the rewritten logs to the first ones byte for byte."""
    run_dir = loop.run(cfg)
    want_eval, want_train = (run_dir / "eval.csv").read_bytes(), without_speed(run_dir / "train.csv")
    assert checkpoint.saved_step(run_dir) == last_checkpoint
    (run_dir / results.DONE).unlink()
    loop.resume(run_dir)
    assert (run_dir / "eval.csv").read_bytes() == want_eval
    assert without_speed(run_dir / "train.csv") == want_train


def stopped_run(tmp_path: Path) -> Path:
    """A run with a checkpoint at step 400 and nothing after it."""
    cfg = tiny(tmp_path / "run", algo="td3", env="Pendulum-v1", replay="erm", explore="an2n",
               total_steps=1000, checkpoint_every=400)
    r = loop.Run(cfg)
    for t in range(400):
        if t % cfg.eval_every == 0:
            r.evaluate(t)
        r.engine.env_step(t)
        if t >= cfg.warmup_steps:
            r.engine.update(t)
    assert r.engine.at_boundary
    r.checkpoint(400)
    r.close()
    return r.run_dir


def test_checkpoint_holds_every_piece_of_state(tmp_path):
    arrays, meta = checkpoint.read(stopped_run(tmp_path))
    assert meta["step"] == 400
    for key in ("replay/key/obs", "replay/non/obs", "explorer/memory/cols", "explorer/gate/window",
                "obs", "agent.key", "agent.critic_target['params']['q']['Dense_0']['kernel']"):
        assert key in arrays, key
    assert len(arrays["replay/key/reward"]) + len(arrays["replay/non/reward"]) == 400
    assert {"rng", "env_rng", "eval_env_rng", "logs", "window", "episodes"} <= set(meta)


def flip_byte(path: Path, at: int) -> None:
    data = bytearray(path.read_bytes())
    data[at] ^= 0x10
    path.write_bytes(bytes(data))


def future_format(path: Path) -> None:
    from safetensors import safe_open
    from safetensors.numpy import save

    with safe_open(str(path), framework="numpy") as f:
        top = json.loads(f.metadata()["ermrl"])
        arrays = {k: f.get_tensor(k) for k in f.keys()}  # noqa: SIM118
    path.write_bytes(save(arrays, metadata={"ermrl": json.dumps({**top, "format": 99})}))


def edit_config(run: Path) -> None:
    info = json.loads((run / "config.json").read_text())
    info["config"]["lr"] = 0.5
    (run / "config.json").write_text(json.dumps(info))


DAMAGE = [
    ("truncated", lambda d: (d / checkpoint.FILENAME).write_bytes(
        (d / checkpoint.FILENAME).read_bytes()[:5000]), "is truncated or corrupt"),
    ("bit flip in the data", lambda d: flip_byte(d / checkpoint.FILENAME, -100),
     "its checksum does not match"),
    ("bit flip in the header", lambda d: flip_byte(d / checkpoint.FILENAME, 40),
     "truncated or corrupt"),
    ("format from the future", lambda d: future_format(d / checkpoint.FILENAME),
     "has format 99; this ermrl reads formats 1 to 2: upgrade ermrl"),
    ("missing", lambda d: (d / checkpoint.FILENAME).unlink(), "has no checkpoint"),
    ("config edited", edit_config, "written with other settings (lr)"),
    ("finished", lambda d: results.mark_done(d), "is finished (DONE); nothing to resume"),
    ("not a run", lambda d: (d / "config.json").unlink(), "is not an ermrl run folder"),
]


@pytest.mark.parametrize("name, damage, message", DAMAGE, ids=[d[0] for d in DAMAGE])
def test_bad_resume_is_one_line_exit_2_and_leaves_the_folder_alone(tmp_path, capsys, name,
                                                                    damage, message):
    run = stopped_run(tmp_path)
    damage(run)
    before = snapshot(run)
    assert main(["resume", str(run)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ermrl resume: error:") and err.count("\n") == 1
    assert message in err
    assert snapshot(run) == before


def test_a_second_writer_is_refused_and_a_stale_lock_taken_over(tmp_path, capsys):
    run = stopped_run(tmp_path)
    lock = results.RunLock(run).acquire()  # a live writer
    before = snapshot(run)
    assert main(["resume", str(run)]) == 2
    assert f"is being written by ermrl pid {os.getpid()}" in capsys.readouterr().err
    assert main(["train", "--env", "Pendulum-v1", "--out", str(run), "--overwrite"]) == 2
    assert "is being written by" in capsys.readouterr().err
    assert snapshot(run) == before
    lock.release()
    (run / results.LOCK).write_text(f"ermrl pid 999999 on {os.uname()[1]} since x\n")  # killed
    assert main(["resume", str(run)]) == 0
    assert results.is_done(run) and not (run / results.LOCK).exists()


def test_non_finite_training_stops_keeps_the_good_checkpoint_and_resumes(tmp_path):
    env = {**os.environ,
           "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    out = tmp_path / "run"
    args = [EXE, "train", "--env", "custom_env:HugeReward", "--algo", "td3", "--total-steps",
            "1000", "--warmup-steps", "200", "--eval-every", "500", "--eval-episodes", "1",
            "--hidden-sizes", "16", "16", "--checkpoint-every", "100", "--no-progress"]
    r = subprocess.run([*args, "--out", str(out)], capture_output=True, text=True, env=env)
    assert r.returncode == 3, r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith("ermrl train: error: non-finite ")
    assert "at step 4" in line and "the last good checkpoint (step 400) is kept" in line
    assert checkpoint.read(out)[1]["step"] == 400 and not results.is_done(out)
    # The env counts its steps in an attribute that no checkpoint can see, so after the resume
    # from step 400 its huge rewards start 400 steps later: the run goes on from 400, then is
    # stopped again, its log holding each evaluation once.
    again = subprocess.run([EXE, "resume", str(out), "--allow-import", "custom_env"],
                           capture_output=True, text=True, env=env)  # the user's own env
    assert again.returncode == 3
    assert "at step 8" in again.stderr and "checkpoint (step 800) is kept" in again.stderr
    assert [row["step"] for row in results.read_csv(out / "eval.csv")] == ["0", "500"]


def test_a_killed_sweep_completes_on_the_second_invocation(tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text('algos = ["td3"]\nvariants = ["erm"]\nenvs = ["Pendulum-v1"]\nseeds = [0, 1]\n'
                    "[overrides]\ntotal_steps = 1800\nwarmup_steps = 300\neval_every = 400\n"
                    "eval_episodes = 2\nhidden_sizes = [32, 32]\ncheckpoint_every = 300\n")
    out = tmp_path / "runs"
    cmd = [EXE, "sweep", "--file", str(grid), "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    wait_for(out / "td3-erm-Pendulum-v1-s0" / checkpoint.FILENAME, proc)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers
    proc.wait()
    assert not results.is_done(out / "td3-erm-Pendulum-v1-s0")
    # Seed 1 runs on the other core and may have finished first on a loaded machine.
    finished = sum(results.is_done(out / f"td3-erm-Pendulum-v1-s{s}") for s in (0, 1))
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "to resume" in r.stdout and f"{2 - finished} done, {finished} skipped" in r.stdout
    for seed in (0, 1):
        run = out / f"td3-erm-Pendulum-v1-s{seed}"
        assert results.is_done(run)
        assert [int(row["step"]) for row in results.read_csv(run / "eval.csv")] == \
            [0, 400, 800, 1200, 1600, 1800]


def test_a_sweep_retries_a_dead_worker_from_its_checkpoint(tmp_path):
    grid = tmp_path / "grid.toml"
    grid.write_text('algos = ["td3"]\nvariants = ["base"]\nenvs = ["custom_env:DiesOnce"]\n'
                    "[overrides]\ntotal_steps = 1000\nwarmup_steps = 200\neval_every = 500\n"
                    "eval_episodes = 1\nhidden_sizes = [16, 16]\ncheckpoint_every = 250\n")
    env = {**os.environ, "ERMRL_TEST_MARKER": str(tmp_path / "marker"),
           "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    out = tmp_path / "runs"
    r = subprocess.run([EXE, "sweep", "--file", str(grid), "--out", str(out)],
                       capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "retrying td3-base-custom_env_DiesOnce-s0 (attempt 2 of 3): killed by signal 9" in r.stdout
    assert "retried td3-base-custom_env_DiesOnce-s0: 2 attempts, done" in r.stdout
    run = out / "td3-base-custom_env_DiesOnce-s0"
    assert results.is_done(run)
    assert [row["step"] for row in results.read_csv(run / "eval.csv")] == ["0", "500", "1000"]
