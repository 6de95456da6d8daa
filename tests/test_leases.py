"""Leases on LOCK files: a run's or a sweep's holder renews its LOCK's mtime while it works, a
LOCK of another host (a shared folder, where flock may not exclude it) counts as held while it is
renewed, and once stale is taken over in one line, by a run or a sweep, with nothing lost."""

import fcntl
import os
import socket
import time

import pytest

from ermrl.cli import main
from ermrl.core import locks, results
from ermrl.core.errors import RunDirError
from ermrl.studies.executors import WORK
from helpers import ermrl, snapshot
from test_reliability import stopped_run
from test_sweep import write_grid

FOREIGN = "ermrl pid 123 on host-b since 2026-12-18 09:00:00\n"
NINE_MINUTES = 9 * 60 + 5


def foreign_lock(folder, age: float = 0.0):
    """A LOCK written by a process on host-b, last renewed `age` seconds ago."""
    path = folder / results.LOCK
    path.write_text(FOREIGN)
    then = time.time() - age
    os.utime(path, (then, then))
    return path


def test_a_foreign_lock_is_held_while_fresh_and_free_once_stale(tmp_path):
    foreign_lock(tmp_path, age=10)
    assert results.holder(tmp_path) == FOREIGN.strip()
    foreign_lock(tmp_path, age=locks.stale_after() + 5)
    assert results.holder(tmp_path) is None


def test_a_fresh_foreign_lock_is_refused_and_a_stale_one_taken_over_in_one_line(tmp_path, capsys):
    path = foreign_lock(tmp_path, age=10)
    before = (path.read_text(), path.stat().st_mtime_ns)
    with pytest.raises(RunDirError, match=r"is being written by ermrl pid 123 on host-b since "
                       r"2026-12-18 09:00:00 \(renewed 10s ago; taken over once not renewed for 2m\)"):
        results.RunLock(tmp_path).acquire()
    assert (path.read_text(), path.stat().st_mtime_ns) == before
    foreign_lock(tmp_path, age=NINE_MINUTES)
    lock = results.RunLock(tmp_path).acquire()
    assert capsys.readouterr().err == (f"ermrl: taking over a stale lock on {tmp_path}: ermrl pid "
                                       "123 on host-b, last renewed 9m ago\n")
    assert results.holder(tmp_path).startswith(f"ermrl pid {os.getpid()} on {socket.gethostname()}")
    lock.release()
    assert not path.exists()


def test_a_stale_lock_whose_flock_outlived_its_host_is_replaced_by_a_new_file(tmp_path, capsys):
    path = foreign_lock(tmp_path, age=NINE_MINUTES)
    dead = os.open(path, os.O_RDWR)  # as an NFS server keeps a lost client's lock
    fcntl.flock(dead, fcntl.LOCK_EX)
    try:
        lock = results.RunLock(tmp_path).acquire()
        assert capsys.readouterr().err.count("taking over a stale lock") == 1
        assert os.stat(path).st_ino != os.fstat(dead).st_ino
        assert results.holder(tmp_path).startswith(f"ermrl pid {os.getpid()} on ")
        lock.release()
    finally:
        os.close(dead)


def test_a_held_lock_is_renewed_and_so_stays_held_for_other_hosts(tmp_path, monkeypatch):
    monkeypatch.setattr(locks, "LEASE_SECONDS", 0.05)
    lock = results.RunLock(tmp_path).acquire()
    path = tmp_path / results.LOCK
    os.utime(path, (0, 0))  # as though a minute had passed with no renewal
    t0 = time.time()
    while path.stat().st_mtime < t0 - 1:
        assert time.time() - t0 < 10, "the lease was not renewed"
        time.sleep(0.02)
    monkeypatch.setattr(socket, "gethostname", lambda: "host-z")  # seen from another machine
    assert results.holder(tmp_path) is not None
    monkeypatch.undo()
    lock.release()
    assert not lock._renewer.is_alive()


def test_a_resume_refuses_a_fresh_foreign_lock_and_takes_a_stale_one_over(tmp_path, capsys):
    run = stopped_run(tmp_path)
    foreign_lock(run, age=10)
    before = snapshot(run)
    assert main(["resume", str(run)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is being written by ermrl pid 123 on host-b" in err
    assert snapshot(run) == before
    foreign_lock(run, age=NINE_MINUTES)
    assert main(["resume", str(run)]) == 0
    assert "taking over a stale lock on" in capsys.readouterr().err
    after = (run / results.EVAL).read_bytes()
    assert after.startswith(before[results.EVAL])  # the evaluations before the checkpoint kept
    assert [r["step"] for r in results.read_csv(run / results.EVAL)] == ["0", "300", "600", "900",
                                                                         "1000"]
    assert results.is_done(run) and not (run / results.LOCK).exists()


def test_a_sweep_refuses_fresh_foreign_locks_and_takes_stale_ones_over(tmp_path):
    grid = write_grid(tmp_path / "grid.toml", algos=[], envs=["Pendulum-v1"], seeds=[0],
                      random=True, overrides={"total_steps": 200, "eval_every": 100,
                                              "eval_episodes": 1})
    out, name = tmp_path / "runs", "random-Pendulum-v1-s0"
    (out / WORK).mkdir(parents=True)
    (out / name).mkdir()
    sweep = ["sweep", "--file", str(grid), "--out", str(out)]
    foreign_lock(out / WORK, age=10)  # a sweep of host-b's at work
    before = snapshot(out)
    r = ermrl(*sweep)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert f"'{out / WORK}' is being swept by ermrl pid 123 on host-b" in r.stderr
    assert snapshot(out) == before
    foreign_lock(out / WORK, age=NINE_MINUTES)  # its machine died; one of its runs is still going
    foreign_lock(out / name, age=10)
    dry = ermrl(*sweep, "--dry-run")
    assert "a sweep is running here" not in dry.stdout and f"running  {name}" in dry.stdout
    r = ermrl(*sweep)
    assert r.returncode == 1
    assert f"taking over a stale lock on {out / WORK}: ermrl pid 123 on host-b" in r.stderr
    assert f"failed {name}: error: '{out / name}' is being written by ermrl pid 123" in r.stdout
    assert (out / name / results.LOCK).read_text() == FOREIGN and not results.is_done(out / name)
    foreign_lock(out / name, age=NINE_MINUTES)  # that run's machine died too
    r = ermrl(*sweep)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 done" in r.stdout and results.is_done(out / name)
    assert not (out / WORK / results.LOCK).exists() and not (out / name / results.LOCK).exists()
