"""The memory a run will hold at its fullest, by part, against the machine's memory."""

import dataclasses

import pytest

from ermrl.algos import ALGOS
from ermrl.core.config import RunConfig
from ermrl.core.errors import ConfigError
from ermrl.replay.sumtree import MinTree, SumTree
from ermrl.training import memory

GIB = 2**30


def test_the_papers_runs_fit_in_a_gib():
    for algo in ALGOS:
        for replay, explore in (("uniform", "gaussian"), ("erm", "an2n"), ("per", "gaussian")):
            cfg = RunConfig(algo=algo, replay=replay, explore=explore)  # 1M steps, HalfCheetah
            assert sum(memory.estimate(cfg, 17, 6).values()) < GIB, (algo, replay)
            memory.check(cfg, 17, 6, memory=2 * GIB)


def test_the_trees_are_counted_as_the_replay_allocates_them():
    for capacity in (1, 31, 32, 33, 1000, 40_000):
        built = sum(level.nbytes for level in SumTree(capacity).levels)
        assert memory._tree(capacity) == built == sum(x.nbytes for x in MinTree(capacity).levels)


def test_the_replay_counts_the_rows_it_can_fill_its_copies_and_what_it_writes_at_once():
    row = 4 * (17 + 6 + 1) + 1  # obs, action, reward in float32, terminated as a byte
    short = RunConfig(total_steps=5000, checkpoint_every=0)
    assert memory.estimate(short, 17, 6)["replay"] == 5000 * row + 8 * 10**6  # + int64 `end`
    saved = dataclasses.replace(short, checkpoint_every=1000)  # a checkpoint copies it twice
    assert memory.estimate(saved, 17, 6)["replay"] == 3 * 5000 * row + 8 * 10**6
    per = dataclasses.replace(short, replay="per")
    assert memory.estimate(per, 17, 6)["replay"] == 5000 * row + 8 * 10**6 + 2 * memory._tree(10**6)
    nstep = dataclasses.replace(short, n_step=3)
    assert memory.estimate(nstep, 17, 6)["replay"] == 5000 * (row + 4 * 17 + 4) + 8 * 10**6
    erm = RunConfig(replay="erm", explore="an2n", total_steps=3 * 10**6, checkpoint_every=0)
    assert memory.estimate(erm, 17, 6)["replay"] == 2 * 10**6 * (row + 8)  # two 1M buffers full


def test_a_run_larger_than_the_machine_is_refused_naming_its_largest_part():
    # Humanoid's 376 + 17: rows of 4 (376 + 17 + 1) + 1 = 1577 bytes, 10^7 of them 14.7 GiB, and
    # 0.07 GiB of `end`; no checkpoint copies; the networks' 0.015 GiB are below what is shown
    humanoid = RunConfig(buffer_size=10**7, total_steps=10**7, checkpoint_every=0)
    with pytest.raises(ConfigError, match=r"about 15\.3 GiB at its fullest \(replay 14\.8, "
                                          r"runtime 0\.5\), more than this machine's 8\.0 GiB: "
                                          r"lower --buffer-size"):
        memory.check(humanoid, 376, 17, memory=8 * GIB)
    memory.check(humanoid, 376, 17, memory=16 * GIB)
    with pytest.raises(ConfigError, match="cannot continue on this machine: resume it on one"):
        memory.check(humanoid, 376, 17, resume=True, memory=8 * GIB)
    wide = RunConfig(hidden_sizes=(65536, 65536), total_steps=1000)
    with pytest.raises(ConfigError, match="lower --hidden-sizes"):
        memory.check(wide, 17, 6, memory=16 * GIB)


def test_the_machines_memory_is_read():
    total = memory.total_memory()
    assert total is None or 2**28 < total < 2**50
