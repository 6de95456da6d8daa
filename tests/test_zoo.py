"""RL Zoo with ermrl (ermrl.sb3.zoo, docs/sb3.md "RL Zoo"): the zoo's own train and enjoy.

Each command runs in a subprocess, as a user runs it: importing rl_zoo3 replaces gymnasium's
TimeLimit for the whole process, which the other tests in this worker must not see.
"""

from __future__ import annotations

import importlib.util
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

# find_spec, not importorskip: importing rl_zoo3 here would patch this worker's TimeLimit
if importlib.util.find_spec("rl_zoo3") is None:
    pytest.skip("RL Zoo is not installed (the test extra has it)", allow_module_level=True)
torch = pytest.importorskip("torch")

from ermrl.sb3 import ERMTD3, LinearReplayBuffer  # noqa: E402
from ermrl.sb3.schedule import LearnSchedule  # noqa: E402
from ermrl.sb3.zoo import main  # noqa: E402  (rl_zoo3 itself is imported only by train/enjoy)

N = 300  # -n: the schedule's T, typed once
TINY = ["-params", "policy_kwargs:dict(net_arch=[32,32])", "learning_starts:100", "batch_size:32"]


def zoo(tmp: Path, *args: str, module: str = "ermrl.sb3.zoo") -> str:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join(sys.path)}
    command = [sys.executable, "-m", module, *args]
    done = subprocess.run(command, cwd=tmp, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    return done.stdout


def train(tmp: Path, *args: str) -> str:
    return zoo(tmp, "train", "--env", "Pendulum-v1", "-n", str(N), "-f", "logs", "--seed", "0",
               "--eval-freq", "-1", "--num-threads", "1", "--save-replay-buffer", *args)


def enjoy(tmp: Path, algo: str, module: str = "ermrl.sb3.zoo") -> str:
    args = ["--algo", algo, "--env", "Pendulum-v1", "-f", "logs", "--no-render", "-n", "200"]
    out = zoo(tmp, *([] if module == "rl_zoo3.enjoy" else ["enjoy"]), *args, module=module)
    assert "1 Episodes" in out and "Mean reward:" in out, out[-1000:]
    return out


def test_zoo_trains_and_enjoys_erm_td3(tmp_path):
    """--algo erm_td3 with the shipped file: AN2N fills its dilemma memory, ERM's schedule ends
    at t/T = 1 with T = -n, the replay buffer is saved and reloads, enjoy plays the model.

    replay_buffer_class is given as the class object (as a Python hyperparameter file gives it):
    the zoo saves it as a !!python/name, on which its own enjoy fails ('ABCMeta' is not
    iterable); ours reads it."""
    out = train(tmp_path, "--algo", "erm_td3", *TINY, "eval_every:100", "eval_episodes:1",
                "replay_buffer_class:__import__('ermrl.sb3').sb3.ERMReplayBuffer")
    config = (tmp_path / "logs/erm_td3/Pendulum-v1_1/Pendulum-v1/config.yml").read_text()
    assert "!!python/name:ermrl.sb3.buffers.ERMReplayBuffer" in config
    assert "hyperparams/erm_td3.yml" in out and "Saving replay buffer" in out
    run = tmp_path / "logs" / "erm_td3" / "Pendulum-v1_1"
    model = ERMTD3.load(run / "Pendulum-v1.zip", device="cpu")
    assert len(model.explorer.memory) > 0  # three evaluation rounds (steps 100, 200, 300)
    buffer = pickle.loads((run / "replay_buffer.pkl").read_bytes())
    assert buffer.size() == N and buffer.progress == pytest.approx(1.0, abs=2 / N)
    assert len(buffer.replay.key) > 0  # AN2N's flags reached the buffer
    enjoy(tmp_path, "erm_td3")


def test_zoo_buffer_route_takes_t_from_n_and_enjoys(tmp_path, capsys):
    """SB3's own TD3 over EREReplayBuffer (td3_ere.yml): the buffer takes T from -n through
    LearnSchedule (the file types no T), and the stock `rl_zoo3.enjoy` plays the model."""
    main(["hyperparams", "td3_ere"])
    conf = capsys.readouterr().out.strip()
    assert "rl_zoo3" not in sys.modules  # `hyperparams` left this worker's gymnasium alone
    out = train(tmp_path, "--algo", "td3", "--conf-file", conf, *TINY)
    assert "Applying normal noise with std 0.1" in out
    run = tmp_path / "logs" / "td3" / "Pendulum-v1_1"
    buffer = pickle.loads((run / "replay_buffer.pkl").read_bytes())
    assert type(buffer).__name__ == "EREReplayBuffer"
    assert buffer.total_timesteps == "learn" and buffer.progress == 1.0  # t/T = N / N
    enjoy(tmp_path, "td3", module="rl_zoo3.enjoy")


def test_learn_schedule_gives_the_buffer_learns_t():
    """In-process, no zoo: total_timesteps='learn' is refused at the first sample without the
    callback; with it, t/T is the model's; a typed T that differs is replaced, with a word (without
    the callback, T=1000 under learn(80) would end the schedule at t/T = 0.08)."""
    from stable_baselines3 import TD3

    from ermrl.sb3 import EREReplayBuffer

    torch.set_num_threads(1)
    kw = dict(learning_starts=50, batch_size=16, seed=0, policy_kwargs=dict(net_arch=[8]))
    with pytest.raises(ValueError, match="LearnSchedule"):
        TD3("MlpPolicy", "Pendulum-v1", replay_buffer_class=EREReplayBuffer,
            replay_buffer_kwargs=dict(total_timesteps="learn"), **kw).learn(60)
    model = TD3("MlpPolicy", "Pendulum-v1", replay_buffer_class=EREReplayBuffer,
                replay_buffer_kwargs=dict(total_timesteps=1000), **kw)
    with pytest.warns(UserWarning, match="total_timesteps=1000 replaced by learn"):
        model.learn(80, callback=LearnSchedule())
    assert model.replay_buffer.progress == 1.0
    linear = LinearReplayBuffer(10, model.observation_space, model.action_space,
                                total_timesteps="learn")
    linear.add(*(np.zeros((1, 3)),) * 2, np.zeros((1, 1)), np.zeros(1), np.zeros(1), [{}])
    assert linear.sample(2).rewards.shape == (2, 1)  # no schedule, so no T needed
