"""The report's figures from synthetic run folders whose numbers are known: the paper's Table 1
cells drawn beside curves of the paper's budget and nowhere else, and the key shares over
training against means computed by hand and ERM's schedule."""

import csv

import numpy as np
import pytest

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
    figs = dict(plots.curves(runs, evals, tmp_path, report.paper_table()))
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
    figs = dict(plots.curves(runs, evals, tmp_path, report.paper_table() if paper else None))
    assert marks(figures["curves_td3"].axes[0]) == []
    assert "diamonds" not in figs["curves_td3"]


def write_train(run_dir, rows):
    with (run_dir / "train.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, ["step", "key_fraction_generated", "key_fraction_batch"])
        w.writeheader()
        w.writerows(rows)


def test_key_shares_are_the_seeds_mean_beside_the_schedule(tmp_path, figures):
    root = tmp_path / "runs"
    total, steps = 10_000, [2000, 4000, 6000, 8000, 10_000]
    gen = {0: [0.1, 0.2, 0.3, 0.1, 0.0], 1: [0.3, 0.0, 0.1, 0.1, 0.2]}
    batch = {0: [0.4, 0.35, 0.3, 0.25, 0.2], 1: [0.2, 0.35, 0.3, 0.25, 0.2]}
    for seed in (0, 1):
        name = fake_run(root, "td3", "erm", "Hopper-v5", seed, [0.0, 1.0], total=total)
        write_train(root / name, [dict(step=s, key_fraction_generated=g, key_fraction_batch=b)
                                  for s, g, b in zip(steps, gen[seed], batch[seed])])
        fake_run(root, "td3", "base", "Hopper-v5", seed, [0.0, 1.0], total=total)  # logs none
    runs, _ = report.load_runs(root)
    figs = dict(plots.key_shares(runs, tmp_path))
    assert list(figs) == ["key_td3_Hopper-v5"]
    flagged, batches = figures["key_td3_Hopper-v5"].axes
    (line,) = flagged.lines
    assert line.get_label() == "TD3+ERM (n=2)"
    np.testing.assert_allclose(line.get_ydata(), np.mean([gen[0], gen[1]], axis=0))
    mean, scheduled = batches.lines
    np.testing.assert_allclose(mean.get_ydata(), np.mean([batch[0], batch[1]], axis=0))
    t = np.array(steps) / total
    np.testing.assert_allclose(scheduled.get_ydata(), np.minimum(0.4 - 0.2 * t, 50 * t))
    assert scheduled.get_label() == "scheduled min(Prt_t, K_t)"


def test_a_report_without_key_logs_has_no_key_figure(tmp_path):
    root = tmp_path / "runs"
    cheetah(root, 300)
    out = tmp_path / "rep"
    make_report(ReportArgs(root, out=out, reps=200))
    assert not list(out.glob("key_*")) and (out / "curves_td3.png").is_file()
