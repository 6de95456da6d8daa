"""The declared analysis of a grid ([analysis]): parsed and checked before anything runs, written
beside the manifest, refused when it would change under runs already made."""

import json

import pytest

from ermrl.core.errors import ConfigError
from ermrl.studies import analysis
from ermrl.studies.analysis import Analysis
from ermrl.studies.grids import parse_grid

GRID = {"algos": ["sac"], "envs": ["Pendulum-v1"], "variants": ["base", "erm", "linear"]}


def test_defaults_and_a_full_table():
    assert parse_grid(GRID).analysis == Analysis()  # not declared: the defaults
    assert Analysis().pairs(["base", "erm", "linear"]) == [("erm", "base"), ("linear", "base")]
    assert Analysis().pairs(["erm", "linear"]) == []
    got = parse_grid({**GRID, "analysis": {"metric": "final", "compare": ["erm > linear", "erm>base"],
                                           "stages": [5, 10], "alphas": [0.01, 0.045]}}).analysis
    assert got == Analysis("final", (("erm", "linear"), ("erm", "base")), 0.05, (5, 10),
                           (0.01, 0.045), "before")
    assert Analysis(metric="last:7").last_k() == 7 and Analysis(metric="final").last_k() is None


@pytest.mark.parametrize(("table", "says"), [
    ({"metric": "last:0"}, "metric must be"),
    ({"metric": "median"}, "metric must be"),
    ({"compare": ["erm > lin"]}, "names 'lin', which is not a learner variant"),
    ({"compare": ["erm > random"]}, "names 'random'"),
    ({"compare": ["erm >> base"]}, "is not \"variant > other variant\""),
    ({"compare": ["erm > erm"]}, "is not \"variant > other variant\""),
    ({"compare": ["erm > base", "erm > base"]}, "twice"),
    ({"compare": "erm > base"}, "must be a list"),
    ({"stages": [5, 10], "alphas": [0.01]}, "one level per stage"),
    ({"stages": [10, 5], "alphas": [0.01, 0.04]}, "increasing"),
    ({"alpha": 1.5}, "between 0 and 1"),
    ({"alphas": [0.01]}, "one level per stage"),
    ({"declared": "maybe"}, "declared must be"),
    ({"metrc": "final"}, "unknown key(s) metrc"),
    ({"pooled": "erm > base"}, "pooled must be a table"),
    ({"pooled": {}}, "compare must be one \"variant > variant\" string"),
    ({"pooled": {"compare": "erm > lin"}}, "names 'lin'"),
    ({"pooled": {"compare": "erm > base", "by": ["task"]}}, "by must list"),
    ({"pooled": {"compare": "erm > base", "without": ["td3"]}}, "without must list cells"),
    ({"pooled": {"compare": "erm > base", "alpha": 0}}, "between 0 and 1"),
    ({"pooled": {"compare": "erm > base", "draws": 5}}, "unknown key(s) draws"),
    ({"pooled": {"compare": "erm > base"}, "stages": [5], "alphas": [0.05]}, "do not go together"),
])
def test_a_bad_table_is_one_line(table, says):
    with pytest.raises(ConfigError, match=None) as e:
        parse_grid({**GRID, "analysis": table}, "'g.toml'")
    assert says in str(e.value) and "\n" not in str(e.value)
    assert str(e.value).startswith("'g.toml': [analysis]")


def test_a_pooled_table_is_read_written_and_checked_against_the_grid(tmp_path):
    table = {"compare": ["erm > base"], "pooled": {"compare": "erm > base", "by": ["env"],
                                                    "without": ["sac Pendulum-v1"]}}
    grid = parse_grid({**GRID, "analysis": table}, "g")
    p = grid.analysis.pooled
    assert (p.compare, p.alpha, p.by, p.without) == (("erm", "base"), 0.05, ("env",),
                                                     (("sac", "Pendulum-v1"),))
    analysis.write(tmp_path, grid.analysis)
    assert analysis.for_folder(tmp_path) == grid.analysis
    assert "pooled" not in Analysis().to_json()  # older folders' analysis.json stay equal
    with pytest.raises(ConfigError, match="without names ddpg Nowhere-v0, not a cell"):
        parse_grid({**GRID, "analysis": {"pooled": {"compare": "erm > base",
                                                    "without": ["ddpg Nowhere-v0"]}}}, "g")


def test_written_read_back_and_not_changed_under_its_runs(tmp_path):
    a = Analysis("last:5", (("erm", "base"),), 0.05, (5, 10), (0.01, 0.045), "before")
    analysis.write(tmp_path, a)
    assert analysis.for_folder(tmp_path) == a
    analysis.write(tmp_path, a)  # the same plan again: fine
    with pytest.raises(ConfigError, match="declares another analysis"):
        analysis.write(tmp_path, Analysis(metric="final", declared="before"))
    assert analysis.for_folder(tmp_path) == a  # nothing overwritten
    assert analysis.for_folder(tmp_path / "none") == Analysis()
    d = tmp_path / "d"
    d.mkdir()
    analysis.write(d, Analysis())  # the defaults may be replaced by a declared plan
    analysis.write(d, a)
    assert json.loads((d / analysis.FILE).read_text())["declared"] == "before"


def test_a_grid_file_names_an_analysis(tmp_path):
    f = tmp_path / "g.toml"
    f.write_text('[analysis]\nmetric = "mean_all"\ncompare = ["erm > base"]\ndeclared = "after"\n')
    assert analysis.read(f) == Analysis("mean_all", (("erm", "base"),), declared="after")
    (tmp_path / "e.toml").write_text("algos = []\n")
    with pytest.raises(ConfigError, match="has no \\[analysis\\] table"):
        analysis.read(tmp_path / "e.toml")


def test_a_sweep_refuses_a_bad_or_changed_analysis_before_writing(tmp_path):
    from ermrl.studies.sweep import SweepArgs, run_sweep

    grid = tmp_path / "g.toml"
    grid.write_text('algos = ["td3"]\nenvs = ["Pendulum-v1"]\nvariants = ["base", "erm"]\n'
                    '[analysis]\ncompare = ["erm > linear"]\n')
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match="names 'linear'"):
        run_sweep(SweepArgs(file=grid, out=out))
    assert not out.exists()
    grid.write_text('algos = ["td3"]\nenvs = ["Pendulum-v1"]\nvariants = ["base", "erm"]\n'
                    '[analysis]\nmetric = "final"\n')
    out.mkdir()
    analysis.write(out, Analysis(metric="last:5", declared="before"))
    with pytest.raises(ConfigError, match="declares another analysis"):
        run_sweep(SweepArgs(file=grid, out=out))
    assert sorted(p.name for p in out.iterdir()) == [analysis.FILE]


def test_a_pair_both_ways_is_one_test():
    with pytest.raises(ConfigError, match="twice"):
        parse_grid({**GRID, "analysis": {"compare": ["erm > base", "base > erm"]}})
