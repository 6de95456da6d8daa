"""The report from synthetic run folders whose numbers are known: Table 1 by hand, unfinished and
missing runs shown as such, the rliable statistics against rliable's own functions."""

import csv
import json
import re

import numpy as np
import pandas as pd
import pytest
from rliable import metrics

from ermrl.core import results
from ermrl.core.config import VARIANTS, RunConfig, to_dict
from ermrl.core.errors import ConfigError
from ermrl.reports import report, stats
from ermrl.reports.render import Strong, markdown_table
from ermrl.reports.report import ReportArgs
from ermrl.reports.report_html import make_report


def fake_run(root, algo, variant, env, seed, returns, done=True, total=300):
    """A finished run's folder; a `variant` of the grid's own naming is ERM with AN2N."""
    known = {**VARIANTS, "random": ("uniform", "gaussian")}
    replay, explore = known.get(variant, ("erm", "an2n"))
    cfg = RunConfig(algo=algo, env=env, seed=seed, replay=replay, explore=explore,
                    total_steps=total, variant_name=None if variant in known else variant)
    d = root / cfg.name
    d.mkdir(parents=True)
    results.write_config(d, to_dict(cfg), cfg.name, cfg.variant, 3, 1)
    with (d / "eval.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "mean_return", "std_return", "mean_length"])
        for i, r in enumerate(returns):
            w.writerow([i * 100, r, 0.0, 10])
    if done:
        results.mark_done(d)
    return cfg.name


def edit_config(run, change):
    """Rewrite a run's config.json through `change(info)`, as another code or machine had made it."""
    info = json.loads((run / "config.json").read_text())
    change(info)
    (run / "config.json").write_text(json.dumps(info))


@pytest.fixture
def runs_dir(tmp_path):
    root = tmp_path / "runs"
    for s, (a, b) in enumerate([(10.0, 20.0), (30.0, 40.0), (20.0, 60.0)]):
        fake_run(root, "td3", "base", "Hopper-v5", s, [0.0, a, b])
        fake_run(root, "td3", "erm", "Hopper-v5", s, [0.0, a + 10, b + 30])
        fake_run(root, "random", "random", "Hopper-v5", s, [1.0, 2.0, 3.0])
    fake_run(root, "td3", "base", "Swimmer-v5", 0, [5.0, 7.0])
    fake_run(root, "td3", "erm", "Swimmer-v5", 0, [5.0, 9.0, 11.0])
    fake_run(root, "td3", "erm", "Swimmer-v5", 1, [5.0, 6.0], done=False)
    manifest = {"format": 1, "runs": {"td3-base-Swimmer-v5-s1": {
        "algo": "td3", "variant": "base", "env": "Swimmer-v5", "seed": 1, "total_steps": 300}}}
    (root / "sweep.json").write_text(json.dumps(manifest))
    return root


def test_table1_matches_numbers_computed_by_hand(runs_dir):
    runs, evals = report.load_runs(runs_dir)
    sc = report.scores(runs, evals)
    final = report.table1(runs, sc, "final").set_index(["row", "env"])
    hop = final.loc[("TD3", "Hopper-v5")]
    assert hop["mean"] == pytest.approx(40.0)
    assert hop["std"] == pytest.approx(np.std([20, 40, 60], ddof=1))
    erm = final.loc[("TD3+ERM", "Hopper-v5")]
    assert erm["mean"] == pytest.approx(70.0) and erm.best and not hop.best
    mean_all = report.table1(runs, sc, "mean_all").set_index(["row", "env"])
    by_hand = np.mean([np.mean([0, 10, 20]), np.mean([0, 30, 40]), np.mean([0, 20, 60])])
    assert mean_all.loc[("TD3", "Hopper-v5"), "mean"] == pytest.approx(by_hand)
    assert final.loc[("Random", "Hopper-v5"), "mean"] == pytest.approx(3.0)
    # Swimmer: one of two TD3+ERM seeds finished, one TD3 seed missing.
    sw = final.loc[("TD3+ERM", "Swimmer-v5")]
    assert (sw.n_done, sw.n_expected, sw["mean"]) == (1, 2, 11.0)
    assert report.cell(sw) == Strong("11.0", " (1/2)")
    assert markdown_table(pd.DataFrame({"x": [report.cell(sw)]})).endswith("| **11.0** (1/2) |")
    wide = report.wide(report.table1(runs, sc, "final"))
    assert wide.loc["TD3", "Hopper-v5"] == "40.0 ± 20.0"
    assert wide.loc["TD3", "Swimmer-v5"] == "7.0 (1/2)"


def test_by_seed_lists_each_finished_run_under_its_seed(runs_dir, tmp_path):
    runs, evals = report.load_runs(runs_dir)
    w = report.by_seed(report.scores(runs, evals), "final")
    assert list(w.columns) == ["seed 0", "seed 1", "seed 2"]
    assert list(w.loc["Hopper-v5 / TD3"]) == ["20.0", "40.0", "60.0"]
    assert list(w.loc["Hopper-v5 / TD3+ERM"]) == ["50.0", "70.0", "90.0"]
    assert list(w.loc["Swimmer-v5 / TD3+ERM"]) == ["11.0", "", ""]  # seed 1 is unfinished
    assert list(w.index).index("Hopper-v5 / TD3") < list(w.index).index("Hopper-v5 / TD3+ERM")
    out = tmp_path / "rep"
    assert make_report(ReportArgs(runs_dir, out=out, reps=200)) == 0
    assert "| Hopper-v5 / TD3 | 20.0 | 40.0 | 60.0 |" in (out / "final_by_seed.md").read_text()


def test_unfinished_and_missing_runs_are_shown(runs_dir, tmp_path):
    out = tmp_path / "rep"
    assert make_report(ReportArgs(runs_dir, out=out, reps=200)) == 0
    status = {r["name"]: r["status"] for r in results.read_csv(out / "runs.csv")}
    assert status["td3-erm-Swimmer-v5-s1"] == "unfinished"
    assert status["td3-base-Swimmer-v5-s1"] == "missing"
    md = (out / "report.md").read_text()
    assert "| td3-erm-Swimmer-v5-s1 | unfinished | 100/300 |" in md
    assert "| td3-base-Swimmer-v5-s1 | missing | – |" in md
    assert "7.0 (1/2)" in md and "TD3+ERM > TD3" in md
    html = (out / "report.html").read_text()
    assert "unfinished" in html and "missing" in html
    # Table 1's bold is the highest mean, which its caption must not let pass for a verdict
    assert "the highest mean per column in bold (a mean, not a verdict: see Verdicts)" in md


def test_paper_table_is_shown_beside_ours(runs_dir, tmp_path):
    out = tmp_path / "rep"
    make_report(ReportArgs(runs_dir, out=out, reps=200))
    text = (out / "table1_vs_paper.csv").read_text()
    assert "Hopper paper" in text and "1939 ± 1442" in text and "2553 ± 852" in text


def test_iqm_and_probability_of_improvement_equal_rliables():
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 5, 8):
        x, y = rng.normal(size=(n, 3)), rng.normal(size=(n + 2, 3))
        y[0] = x[0]
        assert stats.iqm(x)[0] == pytest.approx(metrics.aggregate_iqm(x))
        assert stats.probability_of_improvement(x, y) == pytest.approx(
            metrics.probability_of_improvement(x, y))
    z = rng.normal(size=(4, 2))
    assert stats.probability_of_improvement(z, z) == pytest.approx(0.5)


def test_confidence_intervals_cover_the_point_and_are_reproducible(runs_dir):
    runs, evals = report.load_runs(runs_dir)
    sc = report.scores(runs, evals)
    a1, p1 = stats.aggregates(sc, 500, seed=3)
    a2, p2 = stats.aggregates(sc, 500, seed=3)
    assert a1.equals(a2) and p1.equals(p2)
    assert ((a1.ci_low <= a1.iqm + 1e-12) & (a1.iqm <= a1.ci_high + 1e-12)).all()
    assert set(p1.comparison) == {"TD3+ERM > TD3"}


def test_confidence_intervals_do_not_hang_on_numpys_global_rng():
    """rliable 1.2 resamples with np.random.choice whatever random_state it is given: five runs a
    row give thousands of distinct resamples, so an unseeded global RNG moves the CIs."""
    rng = np.random.default_rng(0)
    rows = [dict(label=lab, algo="sac", variant=v, env="E", seed=s, final=f)
            for lab, v, mu in (("SAC", "base", 0.0), ("SAC+ERM", "erm", 0.3))
            for s, f in enumerate(rng.normal(mu, 1.0, 5))]
    sc = pd.DataFrame(rows)
    np.random.seed(1)
    a1, p1 = stats.aggregates(sc, 300, seed=3)
    after = np.random.random()
    np.random.seed(2)
    a2, p2 = stats.aggregates(sc, 300, seed=3)
    assert a1.equals(a2) and p1.equals(p2)
    np.random.seed(1)
    assert np.random.random() == after  # the caller's global state is left as it was
    # A row added in between (same normalisation) moves no other row's CI.
    mid = sc[sc.label == "SAC"].assign(label="SAC+LINEAR", variant="linear")
    mid = mid.assign(final=mid.final + (sc.groupby("label").final.mean().diff().iloc[-1]) / 2)
    a3, _ = stats.aggregates(pd.concat([sc, mid]), 300, seed=3)
    assert a3[a3.row != "SAC+LINEAR"].reset_index(drop=True).equals(a1)


def test_report_of_an_empty_folder_is_one_clear_error(tmp_path):
    from helpers import ermrl

    (tmp_path / "empty").mkdir()
    r = ermrl("report", str(tmp_path / "empty"))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"ermrl report: error: no ermrl runs under '{tmp_path / 'empty'}' (no */config.json); "
        "run 'ermrl sweep' or 'ermrl train' first"]
    assert not (tmp_path / "empty" / "report").exists()


@pytest.mark.parametrize("seed", [-1, 2**32])
def test_a_bootstrap_seed_numpy_cannot_take_is_refused_before_writing(runs_dir, tmp_path, seed):
    with pytest.raises(ConfigError, match=re.escape(f"--seed must be in [0, 2**32 - 1] (numpy's "
                                                    f"seed range), got {seed}")):
        make_report(ReportArgs(runs_dir=runs_dir, out=tmp_path / "never", seed=seed))
    assert not (tmp_path / "never").exists()


def test_a_folder_holding_one_run_twice_is_one_clear_error(tmp_path):
    """Run folders are found at any depth: two copies of a run (a sweep's folder and an old
    copy inside it) would be two rows of one cell, so the report refuses, writing nothing."""
    from helpers import ermrl

    root = tmp_path / "runs"
    fake_run(root, "td3", "base", "Hopper-v5", 0, [0.0, 10.0])
    fake_run(root / "old", "td3", "base", "Hopper-v5", 0, [0.0, 12.0])
    r = ermrl("report", str(root), "--out", str(tmp_path / "report"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert f"'{root}' holds the same run twice" in r.stderr and "old" in r.stderr
    assert not (tmp_path / "report").exists()


def test_replay_baselines_are_rows_in_the_paper_order(tmp_path):
    root = tmp_path / "runs"
    for v in ("cer", "per", "base", "ere", "erm", "lap"):
        for seed in (0, 1):
            fake_run(root, "sac", v, "Hopper-v5", seed, [0.0, 10.0 + seed + len(v)])
    runs, evals = report.load_runs(root)
    rows = list(dict.fromkeys(report.table1(runs, report.scores(runs, evals), "final").row))
    assert rows == ["SAC", "SAC+ERM", "SAC+PER", "SAC+LAP", "SAC+ERE", "SAC+CER"]
    _, poi = stats.aggregates(report.scores(runs, evals), 200, 0)
    assert len(poi) == 5  # each scheme against SAC with uniform replay


def test_verdicts_follow_the_declared_analysis(runs_dir, tmp_path, capsys):
    """The folder's analysis.json decides the metric and the family; the verdict table is written
    per env as Markdown, CSV and LaTeX; a bad --analysis is one line and writes nothing."""
    from ermrl.studies import analysis

    analysis.write(runs_dir, analysis.Analysis("final", (("erm", "base"),), declared="before"))
    out = tmp_path / "rep"
    assert make_report(ReportArgs(runs_dir=runs_dir, out=out, reps=200)) == 0
    v = pd.read_csv(out / "verdicts.csv")
    hop = v[v.env == "Hopper-v5"].iloc[0]
    # finals 50, 70, 90 against 20, 40, 60, 30 apart: of the 20 splits of 3 + 3, X sums to >= 210
    # ({50,70,90}, {60,70,90}) or <= 120 ({20,40,50}, {20,40,60}) in four: p = 4/20
    assert hop["diff"] == pytest.approx(30.0) and hop.p == pytest.approx(0.2)
    assert hop.verdict == "not distinguishable"
    md = (out / "report.md").read_text()
    assert "The analysis was declared before the runs" in md and "each run's final evaluation" in md
    assert (out / "verdicts_hopper-v5.md").read_text().startswith("|  | seeds |")
    assert "\\begin{tabular}" in (out / "verdicts_hopper-v5.tex").read_text()
    assert "no verdict: the test needs 2 seeds a side, 1 done" in md  # Swimmer: one seed each
    assert "descriptive" in md
    # a bad analysis file: one line, nothing written
    bad = tmp_path / "bad.json"
    bad.write_text('{"metric": "last:0"}')
    with pytest.raises(Exception, match="metric must be") as e:
        make_report(ReportArgs(runs_dir=runs_dir, out=tmp_path / "never", analysis=bad))
    assert "\n" not in str(e.value) and not (tmp_path / "never").exists()


def test_the_status_says_how_many_code_versions_made_the_runs(runs_dir, tmp_path):
    out = tmp_path / "rep"
    make_report(ReportArgs(runs_dir=runs_dir, out=out, reps=200))
    assert "Code: 1 version made these runs" in (out / "report.md").read_text()
    # made by other code; made before provenance was recorded
    edit_config(runs_dir / "td3-erm-Hopper-v5-s0",
                lambda info: info["provenance"].update(source_sha256="f" * 64))
    edit_config(runs_dir / "td3-base-Hopper-v5-s0", lambda info: info.pop("provenance"))
    make_report(ReportArgs(runs_dir=runs_dir, out=out, reps=200))
    md = (out / "report.md").read_text()
    assert "Code: 2 versions made these runs" in md and "ffffffffffff: 1 runs" in md
    assert "1 runs from before config.json recorded it: code unknown" in md
    assert "More than one code version made these runs." in md


def test_the_status_says_how_many_kinds_of_cpu_made_the_runs(runs_dir, tmp_path):
    out = tmp_path / "rep"
    make_report(ReportArgs(runs_dir=runs_dir, out=out, reps=200))
    assert "CPU: 1 kind made these runs" in (out / "report.md").read_text()
    # resumed on another kind of CPU; made before the kind was recorded
    results.record_resume(runs_dir / "td3-erm-Hopper-v5-s0", 100)
    edit_config(runs_dir / "td3-erm-Hopper-v5-s0",
                lambda info: info["resumes"][0].update(cpu_features="f" * 16))
    edit_config(runs_dir / "td3-base-Hopper-v5-s0",
                lambda info: info["provenance"].pop("cpu_features"))
    make_report(ReportArgs(runs_dir=runs_dir, out=out, reps=200))
    md = (out / "report.md").read_text()
    assert "CPU: 2 kinds made these runs" in md and "features ffffffffffffffff: 1 runs" in md
    assert "1 runs from before config.json recorded it: kind unknown" in md
    assert "More than one kind of CPU made these runs" in md


def test_seeds_keeps_those_seeds_only(runs_dir, tmp_path):
    out = tmp_path / "rep"
    make_report(ReportArgs(runs_dir=runs_dir, out=out, reps=200, seeds=(1, 2)))
    seen = pd.read_csv(out / "runs.csv")
    assert set(seen.seed) == {1, 2} and "seed 0" not in (out / "final_by_seed.md").read_text()
    md = (out / "report.md").read_text()
    assert "Seeds 1, 2 only (--seeds): the folder's runs of other seeds are left out" in md
    make_report(ReportArgs(runs_dir=runs_dir, out=tmp_path / "all", reps=200))
    assert "(--seeds)" not in (tmp_path / "all" / "report.md").read_text()
    with pytest.raises(Exception, match="--seeds: no run of seed 7"):
        make_report(ReportArgs(runs_dir=runs_dir, out=tmp_path / "never", seeds=(7,)))
    assert not (tmp_path / "never").exists()


def test_a_stage_takes_the_manifests_seeds_whatever_else_the_folder_holds(tmp_path):
    """Stage 1 is the manifest's seeds 0-4 of each arm. erm seed 4 is damaged and seed 3 missing;
    a finished seed 5 (the plan's stage 2) and a folder added by hand (seed 12, not in the
    manifest) must not stand in for them, so the row waits and names the two seeds."""
    from ermrl.studies import analysis

    root, names = tmp_path / "runs", {}
    for v, shift in (("base", 0.0), ("erm", 50.0)):
        for s in range(6):
            if (v, s) != ("erm", 3):
                names[v, s] = fake_run(root, "td3", v, "Hopper-v5", s, [0.0, s + shift])
    fake_run(root, "td3", "erm", "Hopper-v5", 12, [0.0, 99.0])  # not the plan's
    (root / names["erm", 4] / "config.json").write_text("{garbled")
    manifest = {"format": 1, "runs": {f"td3-{v}-Hopper-v5-s{s}": dict(
        algo="td3", variant=v, env="Hopper-v5", seed=s, total_steps=300)
        for v in ("base", "erm") for s in range(10)}}
    (root / "sweep.json").write_text(json.dumps(manifest))
    analysis.write(root, analysis.Analysis("final", (("erm", "base"),), 0.05, (5, 10),
                                           (0.01, 0.045), "before"))
    out = tmp_path / "rep"
    assert make_report(ReportArgs(runs_dir=root, out=out, reps=200)) == 0
    v = pd.read_csv(out / "verdicts.csv").iloc[0]
    assert v.verdict == ("no verdict: stage 1 needs seeds 0, 1, 2, 3, 4 of each arm; "
                         "not done: erm seeds 3, 4")
    runs, _ = report.load_runs(root)
    bad = runs[runs.status == report.DAMAGED].iloc[0]
    assert (bad.variant, bad.seed) == ("erm", 4)  # a damaged run keeps its place in the plan
    assert report.planned_seeds(runs)[("td3", "Hopper-v5", "erm")] == tuple(range(10))
    # --seeds: the plan becomes the seeds kept, here four a side, fewer than stage 1's five
    assert make_report(ReportArgs(runs_dir=root, out=tmp_path / "sub", reps=200,
                                  seeds=(0, 1, 2, 5))) == 0
    v = pd.read_csv(tmp_path / "sub" / "verdicts.csv").iloc[0]
    assert v.verdict == "no verdict: stage 1 needs 5 seeds a side, 4 done"


def test_normalised_scores_by_hand():
    """0 = the random policy's mean where there is one, else the env's lowest run; 1 = the best
    row's mean. Two arms 10 apart in mean with runs 300 apart stay on a sane scale."""
    sc = pd.DataFrame(dict(env="E", algo="td3", label=["A"] * 3 + ["B"] * 3,
                           final=[100.0, 250.0, 400.0, 110.0, 260.0, 410.0]))
    got = stats.normalised(sc).score.to_numpy()
    # lowest run 100, best row mean 260: unit 160
    np.testing.assert_allclose(got, (sc.final.to_numpy() - 100.0) / 160.0)
    assert got.max() < 2  # the lowest row's mean (250) as 0 gave a unit of 10: scores of -15 to 16
    rnd = pd.DataFrame(dict(env="E", algo="random", label="Random", final=[0.0, 20.0]))
    got = stats.normalised(pd.concat([sc, rnd])).set_index("label").score
    np.testing.assert_allclose(got.loc["A"], (sc.final[:3].to_numpy() - 10.0) / 250.0)


def test_a_declared_pooled_test_waits_for_its_runs_then_is_written(tmp_path):
    from ermrl.studies import analysis
    from ermrl.studies.analysis import Analysis, Pooled

    root = tmp_path / "runs"
    for env in ("Hopper-v5", "Swimmer-v5"):
        for s in range(3):
            fake_run(root, "td3", "base", env, s, [0.0, 10.0 + s])
            fake_run(root, "td3", "erm", env, s, [0.0, 20.0 + s], done=(env, s) != ("Swimmer-v5", 2))
    analysis.write(root, Analysis("final", (("erm", "base"),), declared="before",
                                  pooled=Pooled(("erm", "base"), 0.05, ("env",))))
    make_report(ReportArgs(runs_dir=root, out=tmp_path / "r0", reps=200))  # no sweep.json
    assert "Not computed: the folder has no sweep manifest" in (
        tmp_path / "r0" / "report.md").read_text()
    (root / "sweep.json").write_text(json.dumps({"format": 1, "runs": {
        f"td3-{v}-{e}-s{s}": dict(algo="td3", variant=v, env=e, seed=s, total_steps=300)
        for e in ("Hopper-v5", "Swimmer-v5") for s in range(3) for v in ("base", "erm")}}))
    make_report(ReportArgs(runs_dir=root, out=tmp_path / "r1", reps=200))
    md = (tmp_path / "r1" / "report.md").read_text()
    assert "## The pooled test (declared)" in md and "Not computed yet" in md
    assert not (tmp_path / "r1" / "pooled.csv").exists()
    results.mark_done(root / "td3-erm-Swimmer-v5-s2")
    make_report(ReportArgs(runs_dir=root, out=tmp_path / "r2", reps=200))
    rows = pd.read_csv(tmp_path / "r2" / "pooled.csv")
    assert list(rows.analysis) == ["all cells", "Hopper-v5", "Swimmer-v5"]
    assert rows.p[0] == pytest.approx(2 / 400)  # both cells completely separated: exact, the
    assert rows.p_holm[1] == pytest.approx(2 * 2 / 20)  # two extremes of 400; one cell: 2 of 20
    for f in ("pooled.md", "pooled.tex"):
        assert "all cells" in (tmp_path / "r2" / f).read_text()
    assert "erm ahead of base on average" in (tmp_path / "r2" / "report.html").read_text()
    make_report(ReportArgs(runs_dir=root, out=tmp_path / "r3", reps=200, seeds=(0, 1)))
    assert "Not computed: --seeds selects" in (tmp_path / "r3" / "report.md").read_text()
