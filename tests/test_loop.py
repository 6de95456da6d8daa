"""The training loop: routing of key transitions (spec 11.9), the evaluation protocol (11.10),
ERM end to end on Hopper, and determinism (11.4)."""

import csv
import dataclasses

import numpy as np
import pytest

from ermrl.algos import ALGOS
from ermrl.core import results
from ermrl.core.config import (
    SETTINGS_GROUPS,
    AN2NConfig,
    CERConfig,
    EREConfig,
    ERMConfig,
    LAPConfig,
    PERConfig,
    SACConfig,
    TD3Config,
    to_dict,
)
from ermrl.explore import AN2N, ExploreSettings, make_explorer
from ermrl.replay import DualReplay, ReplaySettings, make_replay
from ermrl.training import kinds, loop
from helpers import tiny


def read(path):
    return list(csv.DictReader(path.open()))


class Recorded:
    """A component passed into the run, delegating to the real one and noting what the loop did."""

    def __init__(self, inner):
        self.inner, self.calls = inner, []

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def __len__(self):
        return len(self.inner)


class RecordedExplorer(Recorded):
    def __call__(self, obs, loc, scale, rng, progress):
        action, key = self.inner(obs, loc, scale, rng, progress)
        self.calls.append((len(self.inner.memory), key))
        return action, key


class RecordedReplay(Recorded):
    def add(self, tr):
        self.calls.append(tr.key)
        self.inner.add(tr)


def test_routing_warmup_and_eval_protocol(tmp_path):
    cfg = tiny(tmp_path / "r", algo="td3", env="Hopper-v5", replay="erm", explore="an2n",
               total_steps=900, an2n=AN2NConfig(gate="threshold", tau_sim=0.5))
    obs_dim, act_dim = 11, 3  # Hopper-v5
    replay = RecordedReplay(make_replay(cfg.replay, obs_dim, act_dim, ReplaySettings.of(cfg)))
    explorer = RecordedExplorer(make_explorer(ExploreSettings.of(cfg), obs_dim, False))
    run = loop.run(cfg, replay=replay, explorer=explorer)
    adds, flags, warm = replay.calls, explorer.calls, cfg.warmup_steps
    assert isinstance(replay.inner, DualReplay) and isinstance(explorer.inner, AN2N)
    assert len(adds) == 900 and not any(adds[:warm])  # warm-up transitions are non-key
    assert [k for _, k in flags] == adds[warm:]  # key iff the big noise was applied at s_t
    assert all(not k for size, k in flags if size == 0)  # no key while the memory is empty
    assert any(adds)
    assert len(replay.inner.key) == sum(adds)  # and the key ones went to the key buffer
    rows = read(run / results.EVAL)
    assert [int(r["step"]) for r in rows] == [0, 300, 600, 900]
    assert [c for c in rows[0] if c.startswith("return_")] == ["return_0", "return_1"]  # 2 eps


@pytest.mark.parametrize("algo", list(ALGOS))
def test_erm_smoke_on_hopper_generates_and_samples_key_transitions(tmp_path, algo):
    cfg = tiny(tmp_path / algo, algo=algo, env="Hopper-v5", replay="erm", explore="an2n",
               total_steps=3000, warmup_steps=500, eval_every=500, log_every=500)
    rows = read(loop.run(cfg) / results.TRAIN)
    after = rows[1:]  # the first row is pure warm-up
    assert max(float(r["key_fraction_generated"]) for r in after) > 0
    assert max(float(r["key_fraction_batch"]) for r in after) > 0
    assert int(rows[-1]["key_buffer_size"]) > 0 and int(rows[-1]["dilemma_size"]) > 0
    assert int(rows[-1]["key_buffer_size"]) + int(rows[-1]["non_key_buffer_size"]) == 3000


@pytest.mark.parametrize("algo,extra", [("td3", dict(replay="erm", explore="an2n")),
                                        ("sac", dict(replay="linear"))])
def test_same_seed_gives_identical_results(tmp_path, algo, extra):
    kw = dict(algo=algo, env="Hopper-v5", total_steps=1200, seed=7, **extra)
    a = loop.run(tiny(tmp_path / "a", **kw))
    b = loop.run(tiny(tmp_path / "b", **kw))
    assert (a / "eval.csv").read_bytes() == (b / "eval.csv").read_bytes()
    cols = [c for c in read(a / "train.csv")[0] if c != "steps_per_sec"]
    ta, tb = read(a / "train.csv"), read(b / "train.csv")
    assert [[r[c] for c in cols] for r in ta] == [[r[c] for c in cols] for r in tb]
    c = loop.run(tiny(tmp_path / "c", **{**kw, "seed": 8}))
    assert (a / "eval.csv").read_bytes() != (c / "eval.csv").read_bytes()


# Every settings group away from its defaults (valid values, each used by some run).
OTHER_GROUPS = dict(
    td3=TD3Config(target_noise=0.3, noise_clip=0.3, policy_delay=3),
    sac=SACConfig(alpha=0.05, init_alpha=0.5, log_std_min=-5.0, log_std_max=1.0),
    erm=ERMConfig(within_buffer="uniform", prt_start=0.3, prt_end=0.1, k_t_coef=10.0),
    an2n=AN2NConfig(n_small=0.1, n_big=0.2, gate="threshold", sac_scale_target="std"),
    per=PERConfig(alpha=0.3, beta0=0.2), lap=LAPConfig(alpha=0.2, min_priority=0.5),
    ere=EREConfig(eta0=0.99, mode="per_step", c_min=100), cer=CERConfig(base="linear"))


@pytest.mark.parametrize("kw", [dict(algo="sac", replay="erm", explore="an2n"),
                                dict(algo="ddpg", replay="cer", cer=CERConfig(base="per")),
                                dict(algo="td3", replay="lap"), dict(algo="random")],
                         ids=["sac-erm", "ddpg-cer-per", "td3-lap", "random"])
def test_settings_groups_a_run_does_not_read_do_not_change_it(tmp_path, kw):
    """groups_read is what lets a sweep skip a finished run after an unrelated default changed
    (an2n's gate for a plain SAC run): it must not leave out a group the run reads."""
    cfg = tiny(tmp_path / "a", env="Pendulum-v1", total_steps=500, **kw)
    groups_read = kinds.groups_read(cfg)
    unread = set(SETTINGS_GROUPS) - groups_read
    assert unread and groups_read <= set(SETTINGS_GROUPS)
    other = dataclasses.replace(cfg, out=tmp_path / "b", **{g: OTHER_GROUPS[g] for g in unread})
    assert kinds.comparable(to_dict(other)) == kinds.comparable(to_dict(cfg))
    a, b = loop.run(cfg), loop.run(other)
    assert (a / "eval.csv").read_bytes() == (b / "eval.csv").read_bytes()
    if kw["algo"] != "random":
        cols = [c for c in read(a / "train.csv")[0] if c != "steps_per_sec"]
        ta, tb = read(a / "train.csv"), read(b / "train.csv")
        assert [[r[c] for c in cols] for r in ta] == [[r[c] for c in cols] for r in tb]
    read_one = dataclasses.replace(cfg, **{g: OTHER_GROUPS[g] for g in groups_read})
    if groups_read:  # and a group it reads does count
        assert kinds.comparable(to_dict(read_one)) != kinds.comparable(to_dict(cfg))


def test_truncation_stores_final_observation_and_bootstraps(tmp_path):
    cfg = tiny(tmp_path / "r", algo="td3", env="Pendulum-v1", total_steps=450, warmup_steps=450,
               max_episode_steps=50)
    r = loop.Run(cfg)
    for t in range(cfg.total_steps):
        r.engine.env_step(t)
    s = r.engine.replay.storage
    assert s.terminated.sum() == 0  # Pendulum never terminates: every end is a truncation
    # at each episode boundary next_obs is the real final observation, not the reset one
    last = s.gather(np.array([len(s) - 1 - 49]))  # rank of the 50th transition (end of ep 1)
    nxt = s.gather(np.array([len(s) - 1 - 50]))  # first transition of episode 2
    assert not np.allclose(last.next_obs, nxt.obs)
    r.close()


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_a_metric_every_update_skipped_logs_nan_without_a_warning(tmp_path):
    """A fixed SAC temperature skips alpha's loss in every update: its train.csv column is nan,
    and numpy's 'Mean of empty slice' is not printed for it."""
    cfg = tiny(tmp_path / "run", algo="sac", env="Pendulum-v1", total_steps=400,
               sac=SACConfig(alpha=0.0))
    rows = results.read_csv(loop.run(cfg) / results.TRAIN)
    learned = [r for r in rows if int(r["step"]) > cfg.warmup_steps]
    assert learned and all(r["critic_loss"] for r in learned)
    assert {r["alpha_loss"] for r in learned} == {"nan"}
