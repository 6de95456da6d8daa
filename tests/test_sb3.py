"""ermrl.sb3: SB3's and sbx's algorithms over ermrl's replays (docs/sb3.md)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces

from ermrl.core.config import ERMConfig, PERConfig
from ermrl.replay import (
    DualReplay,
    Storage,
    Transition,
    annealed_beta,
    per_priority,
    prioritized_replay,
)
from ermrl.replay.samplers import linear
from ermrl.sb3 import (
    ERMDDPG,
    ERMSAC,
    ERMTD3,
    PERDDPG,
    PERSAC,
    PERTD3,
    CERReplayBuffer,
    EREReplayBuffer,
    ERMReplayBuffer,
    LAPReplayBuffer,
    LinearReplayBuffer,
    PrioritizedReplayBuffer,
)
from ermrl.sb3.prioritized import prioritized_critic_loss

torch.set_num_threads(1)
OBS, ACT = spaces.Box(-10, 10, (3,), np.float32), spaces.Box(-1, 1, (2,), np.float32)


def small() -> dict:
    """Fresh each time: SB3's SAC writes into the policy_kwargs it is given."""
    return dict(learning_starts=100, seed=0, policy_kwargs=dict(net_arch=[16, 16]))


def stream(n: int, seed: int = 0):
    """n transitions of one long episode with random key flags."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n + 1, 3)).astype(np.float32)
    for t in range(n):
        yield (obs[t], obs[t + 1], rng.uniform(-1, 1, 2).astype(np.float32),
               float(rng.normal()), bool(rng.random() < 0.3))


def test_erm_buffer_draws_the_rows_dual_replay_draws():
    """Same transitions and key flags, same RNG: the same rows, in the same order, as ermrl's own
    DualReplay, at several points of the key-fraction schedule."""
    buf = ERMReplayBuffer(1000, OBS, ACT, device="cpu", seed=7, total_timesteps=400)
    cfg = ERMConfig(key_capacity=1000, non_capacity=1000)
    dual = DualReplay(Storage(1000, 3, 2), Storage(1000, 3, 2), linear, cfg)
    for i, (o, o2, a, r, key) in enumerate(stream(300)):
        if i % 2:
            buf.next_keys = np.array([key])
            infos = [{}]
        else:  # an env wrapper's flag
            infos = [{"erm_key": key}]
        buf.add(o[None], o2[None], a[None], np.array([r]), np.array([False]), infos)
        dual.add(Transition(o, a, r, o2, False, key))
    rng = np.random.default_rng(7)
    for progress in (0.0, 0.002, 0.3, 0.9):
        buf.progress = progress
        got = buf.sample(64)
        want = dual.sample(64, rng, progress)
        w = want.batch
        for g, x in zip(got[:5], (w.obs, w.action, w.next_obs, w.terminated, w.reward)):
            np.testing.assert_array_equal(g.numpy().reshape(x.shape), x)
        np.testing.assert_array_equal(buf.last_from_key, want.from_key)
    assert 0 < buf.key_fraction() < 1


def test_erm_progress_is_counted_without_an_ermrl_algorithm():
    buf = ERMReplayBuffer(100, OBS, ACT, device="cpu", total_timesteps=40)
    for o, o2, a, r, _ in stream(10):
        buf.add(o[None], o2[None], a[None], np.array([r]), np.array([False]), [{}])
    assert buf.progress == pytest.approx(0.25)


def test_per_weights_are_ermrls_for_the_same_priorities():
    per = PERConfig()
    buf = PrioritizedReplayBuffer(500, OBS, ACT, device="cpu", seed=3, priorities=True)
    buf.start_learning(100, 1000)  # beta from 0.4 at t = 100 to 1 at t = 1000
    own = prioritized_replay(Storage(500, 3, 2), per_priority(per.alpha, per.eps),
                            annealed_beta(per.beta0, per.beta_end, 0.1), per.weight_norm)
    for o, o2, a, r, _ in stream(200):
        buf.add(o[None], o2[None], a[None], np.array([r]), np.array([False]), [{}])
        own.add(Transition(o, a, r, o2, False))
    rng, td_rng = np.random.default_rng(3), np.random.default_rng(1)
    for progress in (0.1, 0.55, 1.0):
        buf.progress = progress
        buf.sample(32)
        want = own.sample(32, rng, progress)
        np.testing.assert_array_equal(buf.last_index, want.slots)
        np.testing.assert_allclose(buf.last_weights.numpy()[:, 0], want.batch.weight, rtol=1e-6)
        td = np.abs(td_rng.normal(size=32))
        buf.update_priorities(td)
        own.update_priorities(want.slots, td)
    # and the weights are PER's: (p_i / p_min)^-beta over the whole buffer, p = (|d| + eps)^alpha
    leaves = own.sampler.sum.leaves(np.arange(200))
    beta = annealed_beta(0.4, 1.0, 0.1)(1.0)
    buf.progress = 1.0
    buf.sample(32)
    expect = (leaves[buf.last_index] / leaves.min()) ** -beta
    np.testing.assert_allclose(buf.last_weights.numpy()[:, 0], expect, rtol=1e-5)


def test_prioritized_critic_loss_weights_huber_and_priorities():
    class Fake:
        td_loss, kappa, last_weights, sent = "weighted_mse", 1.0, None, None

        def update_priorities(self, td):
            self.sent = td

    b = Fake()
    y = torch.tensor([[0.0], [1.0], [2.0]])
    q = (torch.tensor([[0.5], [3.0], [2.0]]), torch.tensor([[-1.0], [1.0], [2.5]]))
    b.last_weights = torch.tensor([[1.0], [0.5], [0.25]])
    loss = prioritized_critic_loss(b, q, y)
    want = np.mean([0.25, 0.5 * 4, 0]) + np.mean([1.0, 0, 0.25 * 0.25])
    assert loss.item() == pytest.approx(want)
    np.testing.assert_allclose(b.sent, [1.0, 2.0, 0.5])
    b.td_loss = "huber"
    hub = lambda d: 0.5 * d * d if abs(d) <= 1 else abs(d) - 0.5
    want = np.mean([hub(0.5), hub(2.0), hub(0)]) + np.mean([hub(-1.0), hub(0), hub(0.5)])
    assert prioritized_critic_loss(b, q, y).item() == pytest.approx(want)


def test_time_limits_and_several_envs():
    for handle, want in ((True, [0, 0, 1, 0]), (False, [1, 0, 1, 0])):
        buf = LinearReplayBuffer(10, OBS, ACT, device="cpu", n_envs=2,
                                 handle_timeout_termination=handle)
        o = np.arange(6, dtype=np.float32).reshape(2, 3)
        for done, infos in (([True, False], [{"TimeLimit.truncated": True}, {}]),
                            ([True, False], [{}, {}])):
            buf.add(o, o + 1, np.zeros((2, 2)), np.ones(2), np.array(done), infos)
        np.testing.assert_array_equal(buf.replay.storage.terminated[:4], want)
        assert buf.size() == 4
        s = buf.sample(8)
        assert s.observations.shape == (8, 3) and s.dones.shape == (8, 1)
        # every row's next observation is its own (obs + 1), whichever env it came from
        np.testing.assert_array_equal(s.next_observations.numpy(), s.observations.numpy() + 1)


def test_ere_episodic_phases_follow_episodes():
    buf = EREReplayBuffer(100, OBS, ACT, device="cpu", total_timesteps=100,
                          ere=dict(mode="episodic"))
    for i, (o, o2, a, r, _) in enumerate(stream(7)):
        buf.add(o[None], o2[None], a[None], np.array([r]), np.array([i == 4]), [{}])
    assert buf.replay.sampler.k_total == 5 and buf.episode_steps == 2


@pytest.mark.parametrize("make, message", [
    (lambda: LinearReplayBuffer(10, spaces.Discrete(3), ACT), "Box observation space"),
    (lambda: LinearReplayBuffer(10, OBS, spaces.Discrete(3)), "continuous actions"),
    (lambda: LinearReplayBuffer(10, OBS, ACT, optimize_memory_usage=True), "optimize_memory"),
    (lambda: ERMReplayBuffer(10, OBS, ACT), "total_timesteps"),
    (lambda: ERMReplayBuffer(10, OBS, ACT, total_timesteps=5, erm=dict(prt=1)), "ERMConfig"),
    (lambda: LinearReplayBuffer(10, OBS, ACT, alpha=0.6),
     "has no option alpha; it takes total_timesteps, seed"),
    (lambda: PrioritizedReplayBuffer(10, OBS, ACT), "PERTD3, PERSAC or PERDDPG"),
    (lambda: EREReplayBuffer(10, OBS, ACT, n_envs=2, total_timesteps=9,
                             ere=dict(mode="episodic")), "one env"),
])
def test_buffers_refuse_what_they_cannot_serve(make, message):
    with pytest.raises(ValueError, match=None) as e:
        make()
    assert message in str(e.value) and "\n" not in str(e.value)


def test_algorithms_refuse_what_they_cannot_serve():
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.noise import NormalActionNoise

    cases = [
        (lambda: SAC("MlpPolicy", "Pendulum-v1", replay_buffer_class=PrioritizedReplayBuffer),
         "PERTD3, PERSAC or PERDDPG"),
        (lambda: ERMTD3("MlpPolicy", "Pendulum-v1", replay_buffer_class=LAPReplayBuffer),
         "PERTD3, PERSAC or PERDDPG"),
        (lambda: TD3("MlpPolicy", "Pendulum-v1", replay_buffer_class=ERMReplayBuffer),
         "total_timesteps"),
        (lambda: ERMTD3("MlpPolicy", "Pendulum-v1",
                        action_noise=NormalActionNoise(np.zeros(1), np.ones(1))), "action_noise"),
        (lambda: ERMSAC("MlpPolicy", "Pendulum-v1", use_sde=True), "gSDE"),
        (lambda: ERMTD3("MlpPolicy", "Pendulum-v1", eval_env=make_vec_env("Pendulum-v1")),
         "VecEnv"),
        (lambda: PERTD3("MlpPolicy", "Pendulum-v1", replay_buffer_class=LinearReplayBuffer),
         "prioritized buffer"),
        (lambda: ERMTD3("MlpPolicy", "Pendulum-v1", an2n=dict(n_bigg=0.4)), "AN2NConfig"),
    ]
    for make, message in cases:
        with pytest.raises(ValueError) as e:
            make()
        assert message in str(e.value), (message, str(e.value))


def test_erm_td3_routes_key_flags_and_saves_and_loads(tmp_path):
    model = ERMTD3("MlpPolicy", "Pendulum-v1", eval_every=300, eval_episodes=1, **small())
    model.learn(700)
    buf = model.replay_buffer
    assert len(model.explorer.memory) == 200  # two rounds of 100 dilemma states
    assert len(buf.replay.key) > 0 and len(buf.replay.key) + len(buf.replay.non) == 700
    assert buf.progress == pytest.approx(1.0)
    model.save(tmp_path / "m.zip")
    model.save_replay_buffer(tmp_path / "buf.pkl")
    again = ERMTD3.load(tmp_path / "m.zip", env=model.get_env())
    obs = np.zeros((1, 3), np.float32)
    np.testing.assert_array_equal(again.predict(obs, deterministic=True)[0],
                                  model.predict(obs, deterministic=True)[0])
    np.testing.assert_array_equal(again.explorer.memory.cols, model.explorer.memory.cols)
    again.load_replay_buffer(tmp_path / "buf.pkl")
    a, b = again.replay_buffer.sample(16), model.replay_buffer.sample(16)
    for x, y in zip(a[:5], b[:5]):
        torch.testing.assert_close(x, y)
    again.learn(200, reset_num_timesteps=False)  # and it goes on
    assert again.replay_buffer.size() == 900


@pytest.mark.parametrize("cls, kw", [
    (ERMSAC, dict(eval_every=300, eval_episodes=1)), (ERMDDPG, dict(eval_every=300, eval_episodes=1)),
    (PERSAC, {}), (PERDDPG, {}), (PERTD3, dict(replay_buffer_class=LAPReplayBuffer)),
])
def test_each_algorithm_runs_and_updates_what_it_owns(cls, kw):
    model = cls("MlpPolicy", "Pendulum-v1", **small(), **kw)
    model.learn(500)
    buf = model.replay_buffer
    if cls in (ERMSAC, ERMDDPG):
        assert len(model.explorer.memory) > 0
    else:  # the TD errors came back: the leaves are no longer all the first priority
        leaves = buf.replay.sampler.sum.leaves(np.arange(buf.size()))
        assert len(np.unique(leaves)) > 100


@pytest.mark.parametrize("cls", [LinearReplayBuffer, CERReplayBuffer, ERMReplayBuffer,
                                 EREReplayBuffer])
def test_sbx_takes_the_buffers(cls):
    sbx = pytest.importorskip("sbx")
    model = sbx.SAC("MlpPolicy", "Pendulum-v1", learning_starts=100, seed=0, replay_buffer_class=cls,
                    replay_buffer_kwargs=dict(total_timesteps=300),
                    policy_kwargs=dict(net_arch=[16, 16]))
    model.learn(300)
    assert model.replay_buffer.size() == 300


def pendulum_return(model) -> float:
    from stable_baselines3.common.evaluation import evaluate_policy
    return evaluate_policy(model, model.get_env(), n_eval_episodes=10)[0]


def learn_kw() -> dict:
    return dict(learning_starts=1000, seed=0, policy_kwargs=dict(net_arch=[64, 64]),
                learning_rate=1e-3)


@pytest.mark.slow
def test_erm_td3_learns_pendulum():
    """8000 steps: -175.6 on 2026-12-18's development machine (SB3's TD3 over the ERM buffer
    below: -204.6), against -1200 to -1600 untrained."""
    model = ERMTD3("MlpPolicy", "Pendulum-v1", eval_every=2000, eval_episodes=5, **learn_kw())
    model.learn(8000)
    assert pendulum_return(model) >= -300


@pytest.mark.slow
def test_sb3_td3_learns_pendulum_with_the_erm_buffer():
    from stable_baselines3 import TD3
    from stable_baselines3.common.noise import NormalActionNoise

    model = TD3("MlpPolicy", "Pendulum-v1", replay_buffer_class=ERMReplayBuffer,
                replay_buffer_kwargs=dict(total_timesteps=8000),
                action_noise=NormalActionNoise(np.zeros(1), 0.1 * np.ones(1)), **learn_kw())
    model.learn(8000)
    assert pendulum_return(model) >= -300


def test_two_envs_with_an2n_and_per():
    from stable_baselines3.common.env_util import make_vec_env

    model = ERMTD3("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=2, seed=0), eval_every=300,
                   eval_episodes=1, **small())
    model.learn(600)
    assert model.replay_buffer.size() == 600 and len(model.explorer.memory) == 200
    per = PERTD3("MlpPolicy", make_vec_env("Pendulum-v1", n_envs=2, seed=0), **small())
    per.learn(400)
    assert per.replay_buffer.size() == 400


@pytest.mark.parametrize("cls", [PrioritizedReplayBuffer, LAPReplayBuffer, EREReplayBuffer,
                                 CERReplayBuffer, ERMReplayBuffer])
def test_buffers_pickle_and_go_on_alike(cls):
    """What save_replay_buffer does: a pickled buffer samples what the original samples."""
    import pickle

    buf = cls(300, OBS, ACT, device="cpu", seed=5, total_timesteps=300, priorities=True)
    for o, o2, a, r, key in stream(200):
        buf.next_keys = np.array([key])
        buf.add(o[None], o2[None], a[None], np.array([r]), np.array([False]), [{}])
    copy = pickle.loads(pickle.dumps(buf))
    for b in (buf, copy):
        b.progress = 0.5
    for _ in range(3):
        x, y = buf.sample(32), copy.sample(32)
        for u, v in zip(x[:5], y[:5]):
            torch.testing.assert_close(u, v)
        if buf.replay.prioritized:
            td = np.linspace(0, 3, 32)
            buf.update_priorities(td)
            copy.update_priorities(td)


def test_cer_with_one_row_more_trains(tmp_path):
    """CER's total='bs+1': a batch of batch_size + 1 rows, the newest last, and SB3 trains on it
    (it was reshaped to batch_size rows and failed on the first sample)."""
    from stable_baselines3 import TD3

    model = TD3("MlpPolicy", "Pendulum-v1", replay_buffer_class=CERReplayBuffer,
                replay_buffer_kwargs=dict(cer=dict(total="bs+1")), batch_size=32, **small())
    model.learn(200)
    s = model.replay_buffer.sample(32)
    assert s.observations.shape == (33, 3) and s.rewards.shape == (33, 1)


def test_tensorboard_runs_are_named_after_the_class(tmp_path, monkeypatch):
    """The name SB3 gives the TensorBoard run (SB3's configure_logger is watched: this
    environment has tensorboardX, not the tensorboard package SB3 writes with)."""
    from stable_baselines3.common import base_class

    names = []
    real = base_class.utils.configure_logger
    monkeypatch.setattr(base_class.utils, "configure_logger",
                        lambda verbose, log, name, *a: names.append(name) or real(verbose, None,
                                                                                  name, *a))
    ERMTD3("MlpPolicy", "Pendulum-v1", eval_every=100, eval_episodes=1, **small()).learn(150)
    PERTD3("MlpPolicy", "Pendulum-v1", **small()).learn(120, tb_log_name="mine")
    assert names == ["ERMTD3", "mine"]


def test_an_erm_buffer_nobody_flags_warns_once():
    """Under a plain SB3 algorithm with no info['erm_key'], ERM is linear replay: said once."""
    box = spaces.Box(-1, 1, (3,), np.float32)
    buf = ERMReplayBuffer(5000, box, spaces.Box(-1, 1, (2,), np.float32), total_timesteps=5000)
    with pytest.warns(UserWarning, match="received 1000 transitions and no key flag") as caught:
        for o, n, a, r, _ in stream(1500):
            buf.add(o, n, a, np.array([r]), np.array([False]), [{}])
    assert len([w for w in caught if "no key flag" in str(w.message)]) == 1
    flagged = ERMReplayBuffer(5000, box, spaces.Box(-1, 1, (2,), np.float32), total_timesteps=5000)
    import warnings as w
    with w.catch_warnings():
        w.simplefilter("error")
        for o, n, a, r, k in stream(1500):
            flagged.add(o, n, a, np.array([r]), np.array([False]), [{"erm_key": k}])


def test_the_prioritized_train_bodies_are_pinned_to_the_sb3_they_copy():
    """PERTD3/PERSAC's train() are copies of SB3's (it has no hook for the critic loss): the
    installed SB3's source must be the one they were copied from, or they are read again."""
    import hashlib
    import inspect

    from stable_baselines3 import SAC, TD3

    from ermrl.sb3.prioritized import COPIED

    now = {f"{c.__name__}.train": hashlib.sha256(inspect.getsource(c.train).encode()).hexdigest()[:16]
           for c in (TD3, SAC)}
    assert now == COPIED, ("SB3's train() changed since ermrl.sb3.prioritized copied it: bring "
                           "the copies in line with the new source, then update COPIED")
