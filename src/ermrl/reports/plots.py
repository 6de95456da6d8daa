"""The report's figures, each saved as PNG and SVG; every function returns [(stem, caption)].

Learning curves in the style of the paper's Figures 4-7 (with its Table 1 cells where our runs
have its budget), the key shares over training and the rliable interval plot; the paper's
diagnostic Figures 1 and 2 are plots_paper.py's. File names go through render.stem, and text
is drawn with matplotlib's math parsing off: a `$` in an env's or variant's name from a run
folder is a character, not the start of a formula that fails to parse.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ermrl.core import results
from ermrl.core.config import LEARNERS, RANDOM
from ermrl.core.folder import Folder
from ermrl.reports.render import stem
from ermrl.reports.report import read_train, task

matplotlib.rcParams["text.parse_math"] = False  # read by each Text as it is made
Figure = tuple[str, str]
PAPER_STEPS = 1_000_000  # the paper trains every learner for 1M steps and reads Table 1 there
COLOURS = {"base": "tab:blue", "erm": "tab:red", "linear": "tab:green", "an2n": "tab:orange",
           "per": "tab:purple", "lap": "tab:brown", "pal": "tab:pink", "ere": "tab:olive",
           "cer": "tab:cyan"}
TAB10 = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
         "tab:gray", "tab:olive", "tab:cyan")


def palette(variants: list[str]) -> dict[str, str]:
    """A colour per variant: the fixed one of COLOURS where it has one, else the next of the
    tab10 colours the others do not take (matplotlib's own cycle starts at base's blue), in
    the order given; the same variants get the same colours in every figure of a report."""
    names = list(dict.fromkeys(variants))
    fixed = {v: COLOURS[v] for v in names if v in COLOURS}
    free = [c for c in TAB10 if c not in fixed.values()] or list(TAB10)
    others = [v for v in names if v not in fixed]
    return {**fixed, **{v: free[i % len(free)] for i, v in enumerate(others)}}


def save(fig: plt.Figure, out: Folder, name: str) -> None:
    """PNG and SVG, each written whole or not at all (savefig writes in place); `name` is a
    render.stem."""
    fig.tight_layout()
    formats: tuple[tuple[str, dict[str, Any]], ...] = ((".png", {"dpi": 110}), (".svg", {}))
    for suffix, kw in formats:
        buf = io.BytesIO()
        fig.savefig(buf, format=suffix[1:], bbox_inches="tight", **kw)  # with a legend below
        out.write(f"{name}{suffix}", buf.getvalue())
    plt.close(fig)


def _band(ax: plt.Axes, evals: pd.DataFrame, names: list[str], text: str,
          colour: str | None) -> bool:
    """Mean +- std over seeds at the steps every seed has (the paper's shading); False where
    there is nothing to draw."""
    ev = evals[evals.name.isin(names)].pivot_table(index="step", columns="name",
                                                   values="mean_return").dropna()
    if ev.empty:
        return False
    m, s = ev.mean(axis=1), ev.std(axis=1, ddof=0)
    ax.plot(ev.index, m, label=f"{text} (n={ev.shape[1]})", color=colour, lw=1.4)
    ax.fill_between(ev.index, m - s, m + s, color=ax.lines[-1].get_color(), alpha=0.2)
    return True


def _finish(ax: plt.Axes, title: str, below: bool = False) -> None:
    """`below`: the legend under the axes (the paper's long labels would cover the curves'
    ends, or run past the figure's edge)."""
    ax.set(title=title, xlabel="environment steps", ylabel="evaluation return")
    if ax.lines and below:
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.25))
    elif ax.lines:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no finished runs", ha="center", transform=ax.transAxes)


def _paper_mark(ax: plt.Axes, paper: pd.DataFrame | None, lab: str, env: str,
                steps: set[int], k: int) -> bool:
    """The paper's Table 1 cell of the row just drawn (mean +- std, its -v2 task) at step 1M,
    only where every one of our runs has the paper's budget: beside a 100k curve it would read
    as a target. `k` shifts the marks of a panel's rows apart."""
    if paper is None or steps != {PAPER_STEPS}:
        return False
    cell = paper[(paper.row == lab) & (task(paper.env) == task(pd.Series([env]))[0])]
    if cell.empty:
        return False
    colour = ax.lines[-1].get_color()
    ax.errorbar([PAPER_STEPS * (1 + 0.012 * k)], [float(cell["mean"].iloc[0])],
                yerr=[float(cell["std"].iloc[0])], fmt="D", ms=5, capsize=4, color=colour,
                label=f"{lab}: the paper's Table 1, {cell.env.iloc[0]} (theirs)")
    return True


def curves(runs: pd.DataFrame, evals: pd.DataFrame, out: Folder,
           paper: pd.DataFrame | None = None) -> list[Figure]:
    """Per algorithm: one panel per env, each variant against the base (Figures 4-6), with the
    paper's Table 1 cells beside runs of its budget; per env: every row on one task (Figure 7a).
    Finished runs only."""
    done = runs[runs.status == "done"]
    envs, figs = sorted(done.env.unique()), []
    present = set(done.algo) - {RANDOM}  # the built-ins in their order, then any of yours
    for algo in [a for a in LEARNERS if a in present] + sorted(present - set(LEARNERS)):
        colours = palette(list(done[done.algo == algo].variant))
        fig, axes = plt.subplots(1, len(envs), figsize=(4.2 * len(envs), 3.4), squeeze=False)
        marked = False
        for ax, env in zip(axes[0], envs):
            here = False
            for k, ((variant, lab), g) in enumerate(done[(done.algo == algo) & (
                    done.env == env)].groupby(["variant", "label"], sort=False)):
                if _band(ax, evals, list(g.name), lab, colours[variant]):
                    here |= _paper_mark(ax, paper, lab, env, set(g.total_steps.astype(int)), k)
            _finish(ax, env, below=here)
            marked |= here
        save(fig, out, f"curves_{algo}")
        figs.append((f"curves_{algo}", f"{algo.upper()}, each variant: mean ± std over "
                                       "seeds of the deterministic evaluation return" + (
                        "; diamonds: the paper's Table 1 (mean ± an unnamed spread, -v2 tasks, "
                        "what it averages unstated), at the end of its 1M steps" if marked else "")))
    for env in envs:
        fig, ax = plt.subplots(figsize=(6, 4))
        for lab, g in done[done.env == env].groupby("label", sort=False):
            _band(ax, evals, list(g.name), lab, None)
        _finish(ax, env)
        name = stem(f"all_{env}")
        save(fig, out, name)
        figs.append((name, f"Every algorithm and variant on {env} (the paper's Figure 7a)"))
    return figs


KEY_SHARES = (("key_fraction_generated", "share of steps AN2N flagged key"),
              ("key_fraction_batch", "share of key rows in the minibatches"))
SCHEDULE = ("prt_start", "prt_end", "k_t_coef")  # all that min(Prt_t, K_t) reads, with T


def _schedule(configs: list[dict]) -> tuple | None:
    """(prt_start, prt_end, k_t_coef, T) where every run of a row reads K_t as a fraction of the
    batch and records the same values; None otherwise (never filled in from today's defaults)."""
    keys = set()
    for c in configs:
        erm = c.get("erm") or {}
        if erm.get("schedule_mode") != "fraction" or "total_steps" not in c or any(
                k not in erm for k in SCHEDULE):
            return None
        keys.add((*(float(erm[k]) for k in SCHEDULE), int(c["total_steps"])))
    return keys.pop() if len(keys) == 1 else None


def _scheduled(key: tuple, steps: np.ndarray) -> np.ndarray:
    """ERM's scheduled key fraction min(Prt_t, K_t) at each step (the loop's t/T)."""
    from ermrl.core.settings import ERMConfig
    from ermrl.replay.dual import key_fraction

    prt_start, prt_end, k_t_coef, total = key
    cfg = ERMConfig(prt_start=prt_start, prt_end=prt_end, k_t_coef=k_t_coef)
    return np.array([key_fraction(cfg, float(t) / total) for t in steps])


def _key_row(axes: np.ndarray, g: pd.DataFrame, lab: str, colour: str | None,
             schedules: dict[tuple, list]) -> bool:
    """One row's two bands; its schedule joins `schedules` (key -> [labels, steps]). False
    where the row drew a batch share but its runs do not record one schedule."""
    logs = {n: t for n, p in zip(g.name, g.path) if (t := read_train(Path(p))) is not None}
    drew = []
    for ax, (col, _) in zip(axes, KEY_SHARES):
        parts = [t[["step", col]].assign(name=n) for n, t in logs.items() if col in t]
        ev = (pd.concat(parts, ignore_index=True).rename(columns={col: "mean_return"})
              if parts else None)
        drew.append(ev is not None and _band(ax, ev, list(logs), lab, colour))
    if not drew[1]:
        return True
    key = _schedule([results.read_config(Path(p))["config"] for p in g.path])
    if key is None:
        return False
    entry = schedules.setdefault(key, [[], set()])
    entry[0].append(lab)
    entry[1].update(int(s) for t in logs.values() for s in t.step)
    return True


def _key_caption(algo: str, env: str, axes: np.ndarray, schedules: dict, unscheduled: list) -> str:
    said = [f"{where}, the {what}" for ax, where, (_, what) in
            zip(axes, ("left", "right"), KEY_SHARES) if ax.lines]
    text = (f"{algo.upper()} on {env}, over training (each train.csv window; mean ± std over "
            f"seeds): {'; '.join(said)}")
    if schedules:
        text += "; dashed, ERM's scheduled fraction min(Prt_t, K_t)"
    if unscheduled:
        text += (f"; no schedule drawn for {', '.join(unscheduled)}, whose runs do not all "
                 "record the same fraction schedule")
    return text


def key_shares(runs: pd.DataFrame, out: Folder) -> list[Figure]:
    """Per algorithm and env: over training, the share of steps AN2N flagged key and the share
    of key rows in the minibatches (each train.csv row's window; mean ± std over seeds), beside
    the scheduled fraction. Finished runs that log them only."""
    figs = []
    done = runs[runs.status == "done"]
    for (algo, env), cell in done.groupby(["algo", "env"], sort=True):
        colours = palette(list(done[done.algo == algo].variant))  # as in curves_<algo>
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.4))
        schedules: dict[tuple, list] = {}
        unscheduled = [lab for (variant, lab), g in cell.groupby(["variant", "label"], sort=False)
                       if not _key_row(axes, g, lab, colours[variant], schedules)]
        if not any(ax.lines for ax in axes):
            plt.close(fig)
            continue
        caption = _key_caption(algo, env, axes, schedules, unscheduled)
        for key, (labels, steps) in schedules.items():
            t = np.array(sorted(steps))
            axes[1].plot(t, _scheduled(key, t), "k--", lw=0.9, label="scheduled min(Prt_t, K_t)"
                         + ("" if len(schedules) == 1 else f" of {', '.join(labels)}"))
        for ax, (_, title) in zip(axes, KEY_SHARES):
            ax.set(title=f"{env}: {title}", xlabel="environment steps", ylabel="share")
            if ax.lines:
                ax.legend(fontsize=8)
            else:
                ax.text(0.5, 0.5, "not logged", ha="center", transform=ax.transAxes)
        name = stem(f"key_{algo}_{env}")
        save(fig, out, name)
        figs.append((name, caption))
    return figs


def intervals(agg: pd.DataFrame, out: Folder) -> list[Figure]:
    if agg.empty:
        return []
    fig, ax = plt.subplots(figsize=(6, 0.5 * len(agg) + 1.2))
    y = np.arange(len(agg))[::-1]
    m, lo, hi = (agg[c].to_numpy(float) for c in ("iqm", "ci_low", "ci_high"))
    ax.errorbar(m, y, xerr=np.stack([m - lo, hi - m]), fmt="o", capsize=4)
    ax.set_yticks(y, agg.row)
    # two lines: as one, the label overran the 6-inch figure beside long row labels
    ax.set(xlabel="IQM of the normalised final return\n(95% stratified-bootstrap CI)")
    save(fig, out, "iqm")
    return [("iqm", "Interquartile mean over runs and tasks of the normalised final return, "
                    "with 95% stratified-bootstrap confidence intervals (rliable)")]
