"""The report's figures from synthetic run folders whose numbers are known: the paper's Table 1
cells drawn beside curves of the paper's budget and nowhere else, and the key shares over
training against means computed by hand and ERM's schedule."""

import csv
import json

import numpy as np
import pytest
from matplotlib.colors import to_hex

from ermrl.core.folder import Folder
from ermrl.reports import plots, report
from ermrl.reports.report import ReportArgs
from ermrl.reports.report_html import make_report
from test_report import fake_run


@pytest.fixture
def figures(monkeypatch):
    """Every figure the report saves, by stem (closing a figure leaves its artists readable)."""
    seen = {}
    save = plots.save

    def keep(fig, out, stem):
        seen[stem] = fig
        save(fig, out, stem)

    monkeypatch.setattr(plots, "save", keep)
    return seen


def marks(ax):
    """(x, y, half the error bar) of each error-bar marker on an axis."""
    out = []
    for c in ax.containers:
        (x,), (y,) = c.lines[0].get_data()
        seg = c.lines[2][0].get_segments()[0]
        out.append((float(x), float(y), float(seg[1][1] - seg[0][1]) / 2))
    return out


def cheetah(root, total):
    for seed in (0, 1):
        fake_run(root, "td3", "base", "HalfCheetah-v5", seed, [0.0, 5000.0 + seed], total=total)
        fake_run(root, "td3", "erm", "HalfCheetah-v5", seed, [0.0, 6000.0 + seed], total=total)
    return report.load_runs(root)


def test_the_papers_cells_stand_beside_runs_of_its_budget(tmp_path, figures):
    runs, evals = cheetah(tmp_path / "runs", plots.PAPER_STEPS)
    figs = dict(plots.curves(runs, evals, Folder(tmp_path), report.paper_table()))
    (ax,) = figures["curves_td3"].axes
    got = sorted(marks(ax), key=lambda m: m[1])
    assert [(round(y), round(e)) for _, y, e in got] == [(7240, 1455), (8795, 1023)]
    assert all(plots.PAPER_STEPS <= x < 1.05 * plots.PAPER_STEPS for x, _, _ in got)
    labels = ax.get_legend_handles_labels()[1]
    assert "TD3: the paper's Table 1, HalfCheetah-v2 (theirs)" in labels
    assert "TD3+ERM: the paper's Table 1, HalfCheetah-v2 (theirs)" in labels
    assert "diamonds: the paper's Table 1" in figs["curves_td3"]
    # the colour of each mark is its row's curve's
    colours = {line.get_label().split(" (n=")[0]: line.get_color() for line in ax.lines
               if "(n=" in line.get_label()}
    assert {c.lines[0].get_color() for c in ax.containers} == set(colours.values())


@pytest.mark.parametrize("total, paper", [(300, True), (plots.PAPER_STEPS, False)])
def test_no_paper_cell_beside_another_budget_or_without_paper(tmp_path, figures, total, paper):
    runs, evals = cheetah(tmp_path / "runs", total)
    figs = dict(plots.curves(runs, evals, Folder(tmp_path), report.paper_table() if paper else None))
    assert marks(figures["curves_td3"].axes[0]) == []
    assert "diamonds" not in figs["curves_td3"]


def test_a_row_of_mixed_budgets_or_unknown_to_the_paper_gets_no_cell(tmp_path, figures):
    root = tmp_path / "runs"
    cheetah(root, plots.PAPER_STEPS)
    fake_run(root, "td3", "erm", "HalfCheetah-v5", 2, [0.0, 1.0], total=300)  # a shorter seed
    for seed in (0, 1):  # TD3+LINEAR is no row of the paper's Table 1
        fake_run(root, "td3", "linear", "HalfCheetah-v5", seed, [0.0, 1.0], total=plots.PAPER_STEPS)
    runs, evals = report.load_runs(root)
    plots.curves(runs, evals, Folder(tmp_path), report.paper_table())
    (ax,) = figures["curves_td3"].axes
    assert [(round(y), round(e)) for _, y, e in marks(ax)] == [(7240, 1455)]  # TD3's alone


def write_train(run_dir, rows, columns=("step", "key_fraction_generated", "key_fraction_batch")):
    with (run_dir / "train.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, columns)
        w.writeheader()
        w.writerows(rows)


def erm_row(root, variant, seeds, total, steps, gen, batch, **erm):
    """An ERM row's runs with train.csv windows; `erm` overrides config.json's ERM settings."""
    for seed in seeds:
        name = fake_run(root, "td3", variant, "Hopper-v5", seed, [0.0, 1.0], total=total)
        write_train(root / name, [dict(step=s, key_fraction_generated=g, key_fraction_batch=b)
                                  for s, g, b in zip(steps[seed], gen[seed], batch[seed])])
        if erm:
            info = json.loads((root / name / "config.json").read_text())
            info["config"]["erm"].update(erm)
            (root / name / "config.json").write_text(json.dumps(info))


STEPS = [2000, 4000, 6000, 8000, 10_000]
GEN = {0: [0.1, 0.2, 0.3, 0.1, 0.0], 1: [0.3, 0.0, 0.1, 0.1, 0.2]}
BATCH = {0: [0.4, 0.35, 0.3, 0.25, 0.2], 1: [0.2, 0.35, 0.3, 0.25, 0.2]}


def test_key_shares_are_the_seeds_mean_beside_the_schedule(tmp_path, figures):
    root, total = tmp_path / "runs", 10_000
    erm_row(root, "erm", (0, 1), total, {0: STEPS, 1: STEPS}, GEN, BATCH)
    for seed in (0, 1):  # the base logs no key column
        name = fake_run(root, "td3", "base", "Hopper-v5", seed, [0.0, 1.0], total=total)
        write_train(root / name, [dict(step=s, critic_loss=1.0) for s in STEPS],
                    ("step", "critic_loss"))
    runs, _ = report.load_runs(root)
    figs = dict(plots.key_shares(runs, Folder(tmp_path)))
    assert list(figs) == ["key_td3_Hopper-v5"]
    assert "left, the share of steps AN2N flagged key; right, the share of key rows" in \
        figs["key_td3_Hopper-v5"] and "dashed, ERM's scheduled fraction" in figs["key_td3_Hopper-v5"]
    flagged, batches = figures["key_td3_Hopper-v5"].axes
    (line,) = flagged.lines
    assert line.get_label() == "TD3+ERM (n=2)"
    np.testing.assert_allclose(line.get_ydata(), np.mean([GEN[0], GEN[1]], axis=0))
    mean, scheduled = batches.lines
    np.testing.assert_allclose(mean.get_ydata(), np.mean([BATCH[0], BATCH[1]], axis=0))
    t = np.array(STEPS) / total
    np.testing.assert_allclose(scheduled.get_ydata(), np.minimum(0.4 - 0.2 * t, 50 * t))
    assert scheduled.get_label() == "scheduled min(Prt_t, K_t)"


def test_each_schedule_is_drawn_once_and_only_where_the_runs_agree(tmp_path, figures):
    root, total, steps = tmp_path / "runs", 10_000, {0: STEPS, 1: STEPS}
    erm_row(root, "erm", (0, 1), total, steps, GEN, BATCH)
    erm_row(root, "erm-b", (0, 1), total, steps, GEN, BATCH, within_buffer="uniform")
    erm_row(root, "erm-c", (0, 1), total, steps, GEN, BATCH, prt_start=0.3)
    erm_row(root, "erm-d", (0,), total, steps, GEN, BATCH, prt_start=0.3)
    erm_row(root, "erm-d", (1,), total, steps, GEN, BATCH, prt_start=0.2)  # its seeds disagree
    runs, _ = report.load_runs(root)
    figs = dict(plots.key_shares(runs, Folder(tmp_path)))
    dashed = [line for line in figures["key_td3_Hopper-v5"].axes[1].lines
              if line.get_linestyle() == "--"]
    assert sorted(line.get_label() for line in dashed) == [
        "scheduled min(Prt_t, K_t) of TD3+ERM, TD3+ERM-B", "scheduled min(Prt_t, K_t) of TD3+ERM-C"]
    t = np.array(STEPS) / total
    by = {line.get_label().split(" of ")[1]: line.get_ydata() for line in dashed}
    np.testing.assert_allclose(by["TD3+ERM-C"], np.minimum(0.3 - 0.1 * t, 50 * t))
    assert figs["key_td3_Hopper-v5"].endswith(
        "no schedule drawn for TD3+ERM-D, whose runs do not all record the same fraction schedule")


def test_seeds_without_a_common_step_draw_nothing(tmp_path, figures):
    root = tmp_path / "runs"
    erm_row(root, "erm", (0, 1), 10_000, {0: STEPS, 1: [s + 500 for s in STEPS]}, GEN, BATCH)
    runs, _ = report.load_runs(root)
    assert plots.key_shares(runs, Folder(tmp_path)) == [] and not figures


def test_an_unreadable_train_log_is_left_out_with_one_line(tmp_path, capsys):
    root = tmp_path / "runs"
    erm_row(root, "erm", (0, 1), 10_000, {0: STEPS, 1: STEPS}, GEN, BATCH)
    bad = root / "td3-erm-Hopper-v5-s1" / "train.csv"
    bad.write_text("")
    out = tmp_path / "rep"
    make_report(ReportArgs(root, out=out, reps=200))
    assert f"report: left out {bad}: No columns to parse from file" in capsys.readouterr().err
    assert "TD3+ERM (n=1)" in (out / "key_td3_Hopper-v5.svg").read_text()


def test_a_report_without_key_logs_has_no_key_figure(tmp_path):
    root = tmp_path / "runs"
    cheetah(root, 300)
    for name in ("td3-base-HalfCheetah-v5-s0", "td3-erm-HalfCheetah-v5-s0"):
        write_train(root / name, [dict(step=s, critic_loss=1.0) for s in STEPS],
                    ("step", "critic_loss"))
    out = tmp_path / "rep"
    make_report(ReportArgs(root, out=out, reps=200))
    assert not list(out.glob("key_*")) and (out / "curves_td3.png").is_file()


def test_a_grids_own_variants_get_colours_of_their_own_in_every_figure(tmp_path, figures):
    """matplotlib's cycle starts at base's blue: a grid's own variant names (erm-var, ...) once
    took it, so SAC and SAC+ERM-VAR were drawn alike."""
    root, total = tmp_path / "runs", 10_000
    erm_row(root, "erm-var", (0, 1), total, {0: STEPS, 1: STEPS}, GEN, BATCH)
    erm_row(root, "erm-var-uniform-within", (0, 1), total, {0: STEPS, 1: STEPS}, GEN, BATCH)
    for seed in (0, 1):
        fake_run(root, "td3", "base", "Hopper-v5", seed, [0.0, 1.0], total=total)
        fake_run(root, "td3", "linear", "Hopper-v5", seed, [0.0, 2.0], total=total)
    runs, evals = report.load_runs(root)
    plots.curves(runs, evals, Folder(tmp_path))
    plots.key_shares(runs, Folder(tmp_path))
    (ax,) = figures["curves_td3"].axes
    curve = {line.get_label().split(" (n=")[0]: to_hex(line.get_color()) for line in ax.lines}
    assert len(curve) == 4 and len(set(curve.values())) == 4  # as drawn: 'tab:blue' is C0
    assert curve["TD3"] == to_hex(plots.COLOURS["base"])
    assert curve["TD3+LINEAR"] == to_hex(plots.COLOURS["linear"])
    flagged, _ = figures["key_td3_Hopper-v5"].axes
    key = {line.get_label().split(" (n=")[0]: to_hex(line.get_color()) for line in flagged.lines}
    assert key == {k: curve[k] for k in ("TD3+ERM-VAR", "TD3+ERM-VAR-UNIFORM-WITHIN")}


def test_palette_keeps_fixed_colours_and_never_repeats_within_ten():
    p = plots.palette(["base", "x", "erm", "y", "x"])
    assert p["base"] == "tab:blue" and p["erm"] == "tab:red"
    assert p["x"] == "tab:orange" and p["y"] == "tab:green"
    many = plots.palette([f"v{i}" for i in range(10)])
    assert len(set(many.values())) == 10
