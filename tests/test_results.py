"""Run-folder contents: the resolved config round-trips, the exported policy matches the JAX one."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ermrl import load_policy
from ermrl.core import results
from ermrl.core.config import AN2NConfig, RunConfig, from_dict, to_dict
from ermrl.training import loop
from helpers import tiny


def test_config_round_trips_through_json():
    cfg = RunConfig(algo="sac", env="Hopper-v5", replay="erm", explore="an2n",
                    hidden_sizes=(64, 32), an2n=AN2NConfig(tau_sim=0.9, gate="quantile"))
    assert from_dict(json.loads(json.dumps(to_dict(cfg)))) == cfg


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_numpy_policy_matches_the_trained_actor(tmp_path, algo):
    cfg = tiny(tmp_path / algo, algo=algo, env="Pendulum-v1", total_steps=400)
    r = loop.Run(cfg)
    e = r.engine
    for t in range(cfg.total_steps):
        e.env_step(t)
        if t >= cfg.warmup_steps:
            e.update(t)
    r.finish()
    saved = json.loads((r.run_dir / "config.json").read_text())
    assert saved["config"]["an2n"]["tau_sim"] == cfg.an2n.tau_sim
    assert set(saved["versions"]) >= {"ermrl", "jax", "flax", "optax", "gymnasium", "mujoco"}
    policy = load_policy(r.run_dir)
    obs = np.random.default_rng(0).standard_normal((32, 3)).astype(np.float32)
    internal = np.asarray(e.agent.act(e.state, jnp.asarray(obs)))  # in [-1, 1]
    np.testing.assert_allclose(policy(obs), 2.0 * internal, atol=1e-5)  # Pendulum: [-2, 2]
    np.testing.assert_allclose(policy(obs[0]), 2.0 * internal[0], atol=1e-5)
    assert jax.tree.leaves(e.agent.actor_params(e.state))


def test_tensorboard_logging(tmp_path):
    pytest.importorskip("tensorboardX")
    run = loop.run(tiny(tmp_path / "tb", env="Pendulum-v1", total_steps=300, tensorboard=True))
    assert any((run / "tb").iterdir())


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_atomic_writes_take_the_mode_of_the_users_umask(tmp_path, umask):
    from ermrl.core.folder import Folder

    old = os.umask(umask)
    try:
        Folder(tmp_path).write("f", b"x")
    finally:
        os.umask(old)
    assert (tmp_path / "f").stat().st_mode & 0o777 == 0o666 & ~umask


def test_a_random_run_releases_its_lock(tmp_path):
    from ermrl.core.config import RunConfig
    from ermrl.training import loop

    d = loop.run(RunConfig(algo="random", env="Pendulum-v1", total_steps=200, eval_every=100,
                           eval_episodes=1, out=tmp_path / "r", progress=False))
    assert results.is_done(d) and not (d / results.LOCK).exists()


def test_a_csv_log_refuses_a_value_it_has_no_column_for(tmp_path):
    """A misspelt column is an error, never a silently dropped value."""
    from ermrl.core.folder import Folder

    with results.CsvLog(Folder(tmp_path), "t.csv", ["step", "key_fraction_batch"]) as log:
        log.row({"step": 1, "key_fraction_batch": 0.25})
        with pytest.raises(ValueError, match="no column for key_fracton_batch"):
            log.row({"step": 2, "key_fracton_batch": 0.25})
    assert (tmp_path / "t.csv").read_text().splitlines() == ["step,key_fraction_batch", "1,0.25"]


def _events(folder):
    """(tag, step) of every scalar in a TensorBoard folder's event files (TFRecord framing)."""
    import struct

    from tensorboardX.proto import event_pb2

    seen = []
    for path in sorted(folder.glob("events.out.tfevents.*")):
        data = path.read_bytes()
        at = 0
        while at < len(data):
            (n,) = struct.unpack("<Q", data[at:at + 8])
            event = event_pb2.Event.FromString(data[at + 12:at + 12 + n])
            at += 12 + n + 4
            seen += [(v.tag, event.step) for v in event.summary.value]
    return seen


def test_a_resumed_run_writes_no_tensorboard_step_twice(tmp_path):
    """The resume trains again from its step-200 checkpoint; TensorBoard had steps to 400."""
    pytest.importorskip("tensorboardX")
    run = loop.run(tiny(tmp_path / "tb", env="Pendulum-v1", total_steps=400, tensorboard=True,
                        checkpoint_every=200, keep_checkpoint=True, eval_every=100))
    first = _events(run / "tb")
    (run / results.DONE).unlink()
    loop.resume(run)
    both = _events(run / "tb")
    assert len(both) == len(set(both)) and set(first) == set(both)  # nothing twice, nothing lost
    assert {s for t, s in both if t == "eval/mean_return"} == {0, 100, 200, 300, 400}
