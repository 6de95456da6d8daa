"""The Ray backend's pieces that need no cluster: what a checkpoint ships, how the driver writes
it and a finished run's files, the inbox's one-per-run bound, ERMRL_RAY_RESOURCES."""

import os
import socket

import pytest

from ermrl.core import results
from ermrl.core.errors import ConfigError
from ermrl.core.folder import Folder
from ermrl.studies import ray_backend
from ermrl.studies.ray_backend import Inbox, checkpoint_files, task_resources, write_checkpoint


def a_run(d, host="elsewhere"):
    """A run folder with a checkpoint and a LOCK of a writer on `host` that renewed it now."""
    d.mkdir(parents=True, exist_ok=True)
    for name, data in ((results.CONFIG, b"{}"), (results.EVAL, b"step\n0\n"),
                       (results.TRAIN, b"step\n"),
                       (results.LOCK, f"ermrl pid 999999 on {host} since y\n".encode())):
        (d / name).write_bytes(data)
    Folder(d).write(results.CHECKPOINT, b"ckpt-1")
    return d


def test_a_checkpoint_ships_with_its_logs_and_config_once_per_version(tmp_path):
    assert checkpoint_files(tmp_path / "none") is None
    d = a_run(tmp_path / "run")
    (d / results.STATES).mkdir()
    (d / results.STATES / "step_0.npz").write_bytes(b"npz")  # --record-states
    sig, files = checkpoint_files(d)
    assert files == {results.CHECKPOINT: b"ckpt-1", results.CONFIG: b"{}",
                     results.EVAL: b"step\n0\n", results.TRAIN: b"step\n",
                     "states/step_0.npz": b"npz"}  # no LOCK
    assert checkpoint_files(d, sig) is None  # already sent
    Folder(d).write(results.CHECKPOINT, b"ckpt-2")  # the run's next one
    sig2, files2 = checkpoint_files(d, sig)
    assert sig2 != sig and files2[results.CHECKPOINT] == b"ckpt-2"


def test_the_driver_writes_the_checkpoint_last(tmp_path, monkeypatch):
    _, files = checkpoint_files(a_run(tmp_path / "node"))
    order = []
    real = Folder.write
    monkeypatch.setattr(Folder, "write",
                        lambda self, name, data: (order.append(name), real(self, name, data)))
    write_checkpoint(tmp_path / "driver" / "run", files)
    assert order[-1] == results.CHECKPOINT and len(order) == 4
    assert (tmp_path / "driver" / "run" / results.CHECKPOINT).read_bytes() == b"ckpt-1"
    write_checkpoint(tmp_path / "again", {"states/step_0.npz": b"npz", **files})
    assert (tmp_path / "again" / "states" / "step_0.npz").read_bytes() == b"npz"


def test_a_finished_run_replaces_the_checkpoint_only_once_done(tmp_path):
    out = tmp_path / "out"
    final = {results.CONFIG: b"{}", results.EVAL: b"step\n0\n9\n", results.DONE: b"done\n"}
    d = a_run(out / "run", socket.gethostname())  # its writer died on this host (pid gone)
    ray_backend._write_back(out, "run", {k: v for k, v in final.items() if k != results.DONE})
    assert (d / results.CHECKPOINT).is_file()  # not done: it still resumes from there
    ray_backend._write_back(out, "run", final)
    assert sorted(p.name for p in d.iterdir()) == sorted(final)  # the dead writer's LOCK too
    d = a_run(out / "other")  # a LOCK another host renewed just now is its lease's to judge
    ray_backend._write_back(out, "other", final)
    assert sorted(p.name for p in d.iterdir()) == sorted([*final, results.LOCK])


def test_the_inbox_holds_the_newest_checkpoint_of_each_run():
    box = Inbox()
    box.put("a", {"x": b"1"})
    box.put("b", {"x": b"1"})
    box.put("a", {"x": b"2"})
    assert box.take() == {"a": {"x": b"2"}, "b": {"x": b"1"}}
    assert box.take() == {}


def test_ray_resources_come_from_the_environment_or_one_clear_line(monkeypatch):
    monkeypatch.delenv(ray_backend.RESOURCES, raising=False)
    assert task_resources() == {}
    monkeypatch.setenv(ray_backend.RESOURCES, '{"worker_node": 0.5}')
    assert task_resources() == {"worker_node": 0.5}
    for bad in ('{"worker_node": 0}', "[1]", "worker_node=1", '{"a": "1"}'):
        monkeypatch.setenv(ray_backend.RESOURCES, bad)
        with pytest.raises(ConfigError) as e:
            task_resources()
        assert len(str(e.value).splitlines()) == 1 and ray_backend.RESOURCES in str(e.value)


def test_an_unshared_node_runs_in_a_temporary_folder_though_it_sees_the_sweeps(tmp_path,
                                                                              monkeypatch):
    from ermrl.core.config import to_dict
    from ermrl.studies.executors import WORK
    from ermrl.studies.grids import expand, parse_grid

    grid = parse_grid({"algos": [], "envs": ["Pendulum-v1"], "random": True,
                       "overrides": {"total_steps": 100, "eval_every": 100, "eval_episodes": 1}})
    out = tmp_path / "runs"
    (cfg,) = expand(grid, out)
    (out / WORK).mkdir(parents=True)
    (out / WORK / "token").write_text("t")
    monkeypatch.setenv(ray_backend.UNSHARED, "1")
    rc, error, files = ray_backend.ray_task(to_dict(cfg), cfg.name, str(out), "t")
    assert (rc, error) == (0, "") and results.DONE in files
    assert not cfg.run_dir().exists()  # the driver writes it, from the files
    assert os.environ[ray_backend.UNSHARED] == "1"
