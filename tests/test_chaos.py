"""The chaos benchmark, small: a 2-run sweep (one per worker) whose workers are SIGKILLed twice at
random moments gives every run's eval.csv byte for byte as an undisturbed sweep."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))

import chaos_sweep


def test_killed_workers_change_no_result(tmp_path, capsys):
    grid = tmp_path / "grid.toml"
    grid.write_text('algos = ["td3"]\nvariants = ["base", "erm"]\nenvs = ["Pendulum-v1"]\n'
                    "seeds = [0]\n[overrides]\ntotal_steps = 1600\nwarmup_steps = 300\n"
                    "eval_every = 400\neval_episodes = 2\nhidden_sizes = [32, 32]\n"
                    "checkpoint_every = 200\n")
    rc = chaos_sweep.main(["--file", str(grid), "--kills", "2", "--gap", "1", "3", "--seed", "1"])
    out = capsys.readouterr().out
    assert "RESULT kills=2 runs=2 identical=2" in out and rc == 0, out
