"""The memory a run will hold at its fullest, by part, against what the machine has free."""

import dataclasses

import pytest

from ermrl.core.config import RunConfig
from ermrl.core.errors import ConfigError
from ermrl.training import memory

GIB = 2**30


def test_the_papers_runs_fit_in_a_quarter_gib():
    for algo in ("ddpg", "td3", "sac"):
        for replay, explore in (("uniform", "gaussian"), ("erm", "an2n"), ("per", "gaussian")):
            cfg = RunConfig(algo=algo, replay=replay, explore=explore)  # 1M steps, HalfCheetah
            assert sum(memory.estimate(cfg, 17, 6).values()) < GIB / 4, (algo, replay)
            memory.check(cfg, 17, 6, free=GIB)


def test_the_replay_counts_the_rows_it_can_fill_and_a_prioritised_one_its_trees():
    row = 4 * (2 * 17 + 6 + 4)
    short = RunConfig(total_steps=5000)
    assert memory.estimate(short, 17, 6)["replay"] == 5000 * row  # 1M slots, 5000 ever filled
    per = dataclasses.replace(short, replay="per")
    assert memory.estimate(per, 17, 6)["replay"] == 5000 * row + 10**6 * 16
    erm = RunConfig(replay="erm", explore="an2n")
    assert memory.estimate(erm, 17, 6)["replay"] == 10**6 * row  # two buffers, 1M steps


def test_a_run_larger_than_the_free_memory_is_refused_naming_its_largest_part():
    # Humanoid's 376 + 17: rows of 4 (2 * 376 + 17 + 4) = 3092 bytes, 10^7 of them 28.8 GiB; the
    # networks' 500,499 parameters (x 32 bytes, 0.015 GiB) are below the 0.05 GiB shown
    humanoid = RunConfig(buffer_size=10**7, total_steps=10**7)
    with pytest.raises(ConfigError, match=r"about 28\.8 GiB at its fullest \(replay 28\.8\), "
                                          r"more than the 16\.0 GiB .* lower --buffer-size"):
        memory.check(humanoid, 376, 17, free=16 * GIB)
    wide = RunConfig(hidden_sizes=(65536, 65536), total_steps=1000)
    with pytest.raises(ConfigError, match="lower --hidden-sizes"):
        memory.check(wide, 17, 6, free=16 * GIB)
