"""Custom variants in sweep grids: [variants.NAME] tables, end to end (folders, config.json,
report rows, --against) and bad tables refused before anything is written."""

import json
import subprocess
import sys

import pytest

from ermrl.core import results
from ermrl.core.errors import ConfigError
from ermrl.studies.grids import expand, load_grid, parse_grid
from helpers import ermrl, snapshot

TINY = """
[overrides]
total_steps = 400
warmup_steps = 200
eval_every = 200
eval_episodes = 2
log_every = 100
hidden_sizes = [16, 16]
"""

GRID = """
algos = ["sac"]
envs = ["Pendulum-v1"]
seeds = [0, 1]

[variants.base]
[variants.erm]
an2n.sac_scale_target = "std"
[variants.erm-var]
replay = "erm"
explore = "an2n"
an2n.sac_scale_target = "variance"
erm.within_buffer = "uniform"
""" + TINY


def test_custom_variant_settings_reach_the_configs(tmp_path):
    (tmp_path / "g.toml").write_text(GRID)
    cfgs = expand(load_grid(None, tmp_path / "g.toml"), tmp_path / "out")
    by = {c.name: c for c in cfgs}
    assert list(by) == [f"sac-{v}-Pendulum-v1-s{s}" for s in (0, 1) for v in ("base", "erm", "erm-var")]
    var = by["sac-erm-var-Pendulum-v1-s0"]
    assert (var.replay, var.explore, var.variant, var.variant_name) == ("erm", "an2n", "erm-var",
                                                                         "erm-var")
    assert (var.an2n.sac_scale_target, var.erm.within_buffer, var.total_steps) == (
        "variance", "uniform", 400)
    erm = by["sac-erm-Pendulum-v1-s0"]  # the built-in keeps its own name and what its table pins
    assert (erm.variant_name, erm.an2n.sac_scale_target, erm.erm.within_buffer) == (
        None, "std", "linear")


BAD = [
    ('[variants.erm]\nreplay = "linear"\nexplore = "gaussian"', "[variants.erm]: 'erm' is a built-in"),
    ('[variants.base]\nexplore = "an2n"', "[variants.base]: 'base' is a built-in"),
    ('[variants.erm]\nan2n.gate = "nope"', "[variants.erm] does not make a valid config"),
    ('[variants.fast]\nreplay = "erm"\nexplore = "an2n"\nan2n.n_bigg = 1.0',
     "[variants.fast]: unknown setting 'an2n.n_bigg'"),
    ('[variants.fast]\nreplay = "erm"\nexplore = "an2n"\nspeed = 1',
     "[variants.fast]: unknown setting 'speed'"),
    ('[variants.fast]\nreplay = "erm"', "[variants.fast] needs explore"),
    ('[variants.fast]\nreplay = "erm"\nexplore = "an2n"\nseed = 3', "[variants.fast] may not set seed"),
    ('[variants.erm]\ncpu = "auto"', "[variants.erm] may not set cpu"),
    ('[variants.fast]\nreplay = "erm"\nexplore = "an2n"\nan2n.tau_sim = 3.0',
     "[variants.fast] does not make a valid config: --an2n.tau-sim must be in [-1, 1]"),
    ('[variants.fast]\nreplay = "erm"\nexplore = "gaussian"',
     "[variants.fast] does not make a valid config: --replay erm needs --explore an2n"),
    ('[variants.fast]\nreplay = "fifo"\nexplore = "an2n"', "[variants.fast] does not make a valid"),
    ('[variants.fast]\nreplay = "erm"\nexplore = "an2n"\nan2n = 1',
     "[variants.fast]: 'an2n' is a group of settings"),
    ('[variants.Fast]\nreplay = "erm"\nexplore = "an2n"', "[variants.Fast]: a variant's name"),
    ('[variants.random]\nreplay = "erm"\nexplore = "an2n"', "[variants.random]: a variant's name"),
    ('variants = {fast = 3}', "[variants.fast] must be a table"),
]


@pytest.mark.parametrize("table, message", BAD)
def test_bad_variant_tables_are_refused_with_nothing_written(tmp_path, table, message):
    grid = tmp_path / "g.toml"
    grid.write_text('algos = ["sac"]\nenvs = ["Pendulum-v1"]\n' + table + "\n" + TINY)
    with pytest.raises(ConfigError) as e:
        expand(load_grid(None, grid), tmp_path / "out")
    assert message in str(e.value) and "\n" not in str(e.value)
    r = ermrl("sweep", "--file", str(grid), "--out", str(tmp_path / "out"))
    assert r.returncode == 2 and r.stderr.startswith("ermrl sweep: error: ") and message in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_a_list_may_only_name_built_ins():
    with pytest.raises(ConfigError, match=r"unknown variant.*define one as a"):
        parse_grid({"algos": ["sac"], "envs": ["Pendulum-v1"], "variants": ["erm-var"]})


def test_variant_name_flag_is_checked():
    from ermrl.core.checks import validate
    from ermrl.core.config import RunConfig

    validate(RunConfig(variant_name="mine-2"))
    for bad in ("erm", "Mine", "random", "a b"):
        with pytest.raises(ConfigError, match="--variant-name must be"):
            validate(RunConfig(variant_name=bad))


@pytest.mark.slow
def test_custom_variants_end_to_end_sweep_report_against(tmp_path):
    (tmp_path / "g.toml").write_text(GRID)
    out, rep = tmp_path / "runs", tmp_path / "report"
    r = ermrl("sweep", "--file", str(tmp_path / "g.toml"), "--out", str(out), "--workers", "2")
    assert r.returncode == 0, r.stdout + r.stderr
    folder = out / "sac-erm-var-Pendulum-v1-s1"
    info = json.loads((folder / results.CONFIG).read_text())
    assert info["variant"] == "erm-var" and info["config"]["variant_name"] == "erm-var"
    assert info["config"]["an2n"]["sac_scale_target"] == "variance"
    (out / results.MANIFEST).unlink()  # the report needs no grid: config.json says it all
    code = ("import sys; from ermrl.cli import main; rc = main(sys.argv[1:]); "
            "assert 'jax' not in sys.modules; sys.exit(rc)")
    p = subprocess.run([sys.executable, "-c", code, "report", str(out), "--out", str(rep),
                        "--reps", "200", "--against", "erm"], capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    table = (rep / "table1_final.md").read_text()
    rows = [line.split("|")[1].strip() for line in table.splitlines()[2:]]
    assert rows == ["SAC", "SAC+ERM", "SAC+ERM-VAR"]
    poi = (rep / "probability_of_improvement.csv").read_text()
    for comparison in ("SAC+ERM > SAC", "SAC+ERM-VAR > SAC", "SAC+ERM-VAR > SAC+ERM",
                       "SAC > SAC+ERM"):
        assert comparison in poi
    keys = (rep / "key_fractions.csv").read_text()
    assert "SAC+ERM-VAR" in keys and "SAC+ERM," in keys and "SAC," not in keys
    assert "SAC+ERM-VAR" in (rep / "report.html").read_text()
    before = snapshot(tmp_path)
    bad = ermrl("report", str(out), "--out", str(rep), "--against", "nope")
    assert bad.returncode == 2 and "--against 'nope': no run of that variant" in bad.stderr
    assert snapshot(tmp_path) == before
