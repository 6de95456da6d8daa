"""n-step returns through ermrl.sb3: every buffer takes SB3's `n_steps`/`gamma` and stores what
SB3's own NStepReplayBuffer computes from the same transitions, bit for bit; its samples carry
SB3's `discounts`, which SB3's, sbx's and ermrl's train() bootstrap with."""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer

from ermrl.sb3 import (
    BUFFERS,
    ERMTD3,
    PERTD3,
    ERMReplayBuffer,
    LinearReplayBuffer,
)

torch.set_num_threads(1)
OBS, ACT = spaces.Box(-np.inf, np.inf, (3,), np.float32), spaces.Box(-1, 1, (2,), np.float32)
GAMMA = 0.97


def episodes(steps: int, seed: int):
    """(obs, next_obs, action, reward, done, info, key): episodes of random length that end on a
    terminal or on a time limit (SB3's done and TimeLimit.truncated)."""
    rng = np.random.default_rng(seed)
    o = rng.normal(size=3)
    for _ in range(steps):
        o2, end = rng.normal(size=3), rng.random() < 0.1
        cut = end and rng.random() < 0.5
        yield (o, o2, rng.uniform(-1, 1, 2), rng.normal(), end,
               {"TimeLimit.truncated": True} if cut else {}, rng.random() < 0.3)
        o = rng.normal(size=3) if end else o2


def storages(replay) -> list:
    if hasattr(replay, "key"):  # ERM's two
        return [replay.key, replay.non]
    return [replay.base.storage if hasattr(replay, "base") else replay.storage]


def rows(buf) -> dict[bytes, tuple]:
    """Every stored row, by its observation (each step's is distinct)."""
    out = {}
    for s in storages(buf.replay):
        b = s.gather(np.arange(len(s)))
        for i in range(len(b.reward)):
            out[b.obs[i].tobytes()] = (b.action[i].tobytes(), b.reward[i], b.next_obs[i].tobytes(),
                                       b.terminated[i], b.discount[i])
    return out


def sb3_rows(sb: NStepReplayBuffer, m: int) -> dict[bytes, tuple]:
    x = [t.numpy() for t in sb._get_samples(np.arange(m))]
    return {x[0][i].tobytes(): (x[1][i].tobytes(), x[4][i, 0], x[2][i].tobytes(), x[3][i, 0],
                                x[5][i, 0]) for i in range(m)}


@pytest.mark.parametrize("n", [3, 9])  # 9: past numpy's 8-wide pairwise sums
@pytest.mark.parametrize("kind", list(BUFFERS))
def test_every_buffer_stores_what_sb3s_n_step_buffer_computes(kind, n):
    sb = NStepReplayBuffer(500, OBS, ACT, device="cpu", n_steps=n, gamma=GAMMA)
    buf = BUFFERS[kind](500, OBS, ACT, device="cpu", n_steps=n, gamma=GAMMA, total_timesteps=300,
                        priorities=True)
    for o, o2, a, r, done, info, key in episodes(300, seed=n):
        buf.next_keys = np.array([key])
        for b in (sb, buf):
            b.add(o[None], o2[None], a[None], np.array([r]), np.array([done]), [info])
    ours = rows(buf)
    assert 300 - n < len(ours) <= 300  # the newest steps wait for their windows to close
    assert ours == sb3_rows(sb, len(ours))  # rewards, discounts, next obs, dones: exactly


def test_samples_carry_discounts_and_one_step_samples_none():
    one, three = (LinearReplayBuffer(100, OBS, ACT, device="cpu", seed=0, n_steps=n) for n in (1, 3))
    for o, o2, a, r, done, info, _ in episodes(60, seed=1):
        for b in (one, three):
            b.add(o[None], o2[None], a[None], np.array([r]), np.array([done]), [info])
    assert one.sample(8).discounts is None
    s = three.sample(8)
    assert s.discounts.shape == (8, 1) and s.discounts.dtype == torch.float32
    assert set(s.discounts[:, 0].tolist()) <= set((0.99 ** np.arange(1, 4, dtype=np.float32)).tolist())


def test_two_envs_fold_their_own_steps():
    both = LinearReplayBuffer(500, OBS, ACT, device="cpu", n_envs=2, n_steps=3, gamma=GAMMA)
    apart = [LinearReplayBuffer(500, OBS, ACT, device="cpu", n_steps=3, gamma=GAMMA) for _ in range(2)]
    for s0, s1 in zip(episodes(150, seed=2), episodes(150, seed=3)):
        (o, o2, a, r, d, info, _), (p, p2, b, q, e, jnfo, _) = s0, s1
        both.add(np.stack([o, p]), np.stack([o2, p2]), np.stack([a, b]), np.array([r, q]),
                 np.array([d, e]), [info, jnfo])
        apart[0].add(o[None], o2[None], a[None], np.array([r]), np.array([d]), [info])
        apart[1].add(p[None], p2[None], b[None], np.array([q]), np.array([e]), [jnfo])
    assert rows(both) == {**rows(apart[0]), **rows(apart[1])}


def test_pending_steps_survive_save_replay_buffer():
    buf = ERMReplayBuffer(500, OBS, ACT, device="cpu", seed=0, n_steps=4, total_timesteps=200)
    stream = list(episodes(200, seed=4))
    for i, (o, o2, a, r, done, info, key) in enumerate(stream):
        buf.next_keys = np.array([key])
        buf.add(o[None], o2[None], a[None], np.array([r]), np.array([done]), [info])
        if i == 120:
            assert buf.nstep[0].pending  # mid-window
            copy = pickle.loads(pickle.dumps(buf))
        elif i > 120:
            copy.next_keys = np.array([key])
            copy.add(o[None], o2[None], a[None], np.array([r]), np.array([done]), [info])
    assert rows(copy) == rows(buf)


def small() -> dict:
    return dict(learning_starts=100, seed=0, policy_kwargs=dict(net_arch=[16, 16]))


def test_sb3s_td3_and_ermrls_algorithms_train_on_n_step_buffers():
    from stable_baselines3 import TD3

    td3 = TD3("MlpPolicy", "Pendulum-v1", gamma=0.9, replay_buffer_class=LinearReplayBuffer,
              replay_buffer_kwargs=dict(n_steps=3), **small())
    assert (td3.replay_buffer.n_steps, td3.replay_buffer.gamma) == (3, 0.9)  # the algorithm's gamma
    td3.learn(250)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3's "n_steps is ignored with a custom buffer" is not due
        erm = ERMTD3("MlpPolicy", "Pendulum-v1", n_steps=3, eval_every=200, eval_episodes=1,
                     **small())
    assert erm.replay_buffer.n_steps == 3 and erm.replay_buffer.gamma == erm.gamma
    erm.learn(250)
    per = PERTD3("MlpPolicy", "Pendulum-v1", replay_buffer_kwargs=dict(n_steps=3), **small())
    per.learn(250)
    leaves = per.replay_buffer.replay.sampler.sum.leaves(np.arange(per.replay_buffer.size()))
    assert len(np.unique(leaves)) > 50  # it trained, TD errors back, on n-step targets


@pytest.mark.parametrize("make, message", [
    (lambda: LinearReplayBuffer(10, OBS, ACT, n_steps=0),
     "LinearReplayBuffer: n_steps must be in [1, 100000], got 0"),
    (lambda: LinearReplayBuffer(10, OBS, ACT, n_steps=3, gamma=1.5),
     "LinearReplayBuffer: gamma must be in [0, 1], got 1.5"),
    (lambda: LinearReplayBuffer(10, OBS, ACT, n_steps=2.5),
     "LinearReplayBuffer: n_steps must be int, got 2.5"),
    (lambda: ERMTD3("MlpPolicy", "NoSuchEnv-v0", n_steps=3,
                    replay_buffer_kwargs=dict(n_steps=2)),
     "ERMTD3: n_steps=3 and replay_buffer_kwargs' n_steps=2 differ; give one of them"),
])
def test_bad_n_step_options_are_one_line(make, message):
    with pytest.raises(ValueError) as e:
        make()
    assert str(e.value) == message


def test_a_gamma_that_is_not_the_algorithms_is_refused():
    from stable_baselines3 import TD3

    with pytest.raises(ValueError) as e:
        TD3("MlpPolicy", "Pendulum-v1", gamma=0.9, replay_buffer_class=LinearReplayBuffer,
            replay_buffer_kwargs=dict(n_steps=3, gamma=0.99))
    assert str(e.value) == ("LinearReplayBuffer: gamma=0.99 is not TD3's gamma=0.9; leave it out "
                            "(the algorithm's is taken)")


def test_sbx_bootstraps_with_the_buffers_discounts():
    sbx = pytest.importorskip("sbx")
    model = sbx.SAC("MlpPolicy", "Pendulum-v1", learning_starts=100, seed=0, gamma=0.95,
                    replay_buffer_class=LinearReplayBuffer, replay_buffer_kwargs=dict(n_steps=3),
                    policy_kwargs=dict(net_arch=[16, 16]))
    buf, seen = model.replay_buffer, []
    draw = buf.sample
    buf.sample = lambda *a, **k: seen.append(draw(*a, **k)) or seen[-1]
    model.learn(300)
    assert buf.gamma == 0.95 and len(seen) == 200
    assert all(s.discounts is not None for s in seen)  # what sbx's train() reads
