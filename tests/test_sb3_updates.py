"""Under gradient_steps > 1 every update gets a mini-batch of its own from ermrl's buffers, with
SB3 (one sample() per update) and with sbx (one sample() of gradient_steps x batch_size rows,
sliced in order): CER's newest row ends each one, ERE's window moves once per update, ERM puts
its key rows in each."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from ermrl.sb3 import CERReplayBuffer, EREReplayBuffer, ERMReplayBuffer, PrioritizedReplayBuffer

torch.set_num_threads(1)
BATCH, STEPS, STEPS_LEARNING = 16, 4, 130  # 30 train() calls of 4 updates after 100 random steps


def recording(cls: type) -> type:
    """`cls` that keeps, for each sample() call, the rows it returned, the newest stored
    observation at the time and which rows came from ERM's key buffer."""

    class Recording(cls):
        def sample(self, batch_size, env=None):
            out = super().sample(batch_size, env)
            store = getattr(self.replay, "base", self.replay)
            store = getattr(store, "storage", None)
            newest = None if store is None else store.gather_slots(store.slots(np.zeros(1, int))).obs
            self.calls = [*getattr(self, "calls", []),
                          (out.observations.numpy(), newest, np.asarray(self.last_from_key))]
            return out

    return Recording


class EveryThirdIsKey(gym.Wrapper):
    def __init__(self, env):
        super().__init__(env)
        self.t = 0

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        self.t += 1
        return obs, r, term, trunc, {**info, "erm_key": self.t % 3 == 0}


def model(lib: str, buffer: type, env="Pendulum-v1", record: bool = True):
    if lib == "sbx":
        algo = pytest.importorskip("sbx").SAC
    else:
        from stable_baselines3 import SAC as algo
    return algo("MlpPolicy", env, learning_starts=100, batch_size=BATCH, gradient_steps=STEPS,
                seed=0, policy_kwargs=dict(net_arch=[16, 16]),
                replay_buffer_class=recording(buffer) if record else buffer,
                replay_buffer_kwargs=dict(total_timesteps=STEPS_LEARNING))


def mini_batches(calls, index: int) -> list[np.ndarray]:
    """What each update trained on: sbx slices its one call in order, SB3 calls once each."""
    return [x[i:i + BATCH] for c in calls for x in [c[index]] for i in range(0, len(x), BATCH)]


@pytest.mark.parametrize("lib", ["sb3", "sbx"])
def test_cer_newest_row_ends_every_mini_batch(lib):
    m = model(lib, CERReplayBuffer)
    m.learn(STEPS_LEARNING)
    calls = m.replay_buffer.calls
    assert len(calls) == (STEPS * 30 if lib == "sb3" else 30)
    batches = [(b, c[1]) for c in calls for b in mini_batches([c], 0)]
    assert len(batches) == m._n_updates == STEPS * 30
    for rows, newest in batches:
        np.testing.assert_array_equal(rows[-1], newest[0])


@pytest.mark.parametrize("lib", ["sb3", "sbx"])
def test_ere_window_moves_once_per_update(lib):
    m = model(lib, EREReplayBuffer, record=False)  # the buffer as users pass it
    m.learn(STEPS_LEARNING)
    assert m.replay_buffer.replay.sampler.updates == m._n_updates == STEPS * 30


@pytest.mark.parametrize("lib", ["sb3", "sbx"])
def test_erm_puts_its_key_rows_in_every_mini_batch(lib):
    m = model(lib, ERMReplayBuffer, EveryThirdIsKey(gym.make("Pendulum-v1")))
    m.learn(STEPS_LEARNING)
    for call in m.replay_buffer.calls:
        counts = [int(k.sum()) for k in mini_batches([call], 2)]
        assert len(set(counts)) == 1, counts  # one train() call: one t/T, the same share in each
    assert counts[0] > 0


def test_per_under_sbx_is_refused_in_plain_words():
    sbx = pytest.importorskip("sbx")
    with pytest.raises(ValueError) as e:
        sbx.SAC("MlpPolicy", "Pendulum-v1", replay_buffer_class=PrioritizedReplayBuffer)
    assert str(e.value) == (
        "PrioritizedReplayBuffer cannot serve sbx's SAC: sbx has no weighted-loss counterpart of "
        "PERTD3/PERSAC/PERDDPG (none of its algorithms applies importance weights or LAP's Huber "
        "loss and sends back TD errors); use SB3's torch classes ermrl.sb3.PERTD3, PERSAC or "
        "PERDDPG")
