"""The report's figures, each saved as PNG and SVG; every function returns [(stem, caption)].

Learning curves in the style of the paper's Figures 4-7, Figure 2 (linear vs uniform sampler),
Figure 1 (state drift between two training stages) and the rliable interval plot.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from ermrl.core import results
from ermrl.core.atomic import write_bytes_atomic
from ermrl.core.config import LEARNERS

Figure = tuple[str, str]
COLOURS = {"base": "tab:blue", "erm": "tab:red", "linear": "tab:green", "an2n": "tab:orange",
           "per": "tab:purple", "lap": "tab:brown", "pal": "tab:pink", "ere": "tab:olive",
           "cer": "tab:cyan"}


def save(fig: plt.Figure, out: Path, stem: str) -> None:
    """PNG and SVG, each written whole or not at all (savefig writes in place)."""
    fig.tight_layout()
    for suffix, kw in ((".png", {"dpi": 110}), (".svg", {})):
        buf = io.BytesIO()
        fig.savefig(buf, format=suffix[1:], **kw)
        write_bytes_atomic(out / f"{stem}{suffix}", buf.getvalue())
    plt.close(fig)


def _band(ax: plt.Axes, evals: pd.DataFrame, names: list[str], text: str, colour: str | None) -> None:
    """Mean +- std over seeds at the steps every seed has (the paper's shading)."""
    ev = evals[evals.name.isin(names)].pivot_table(index="step", columns="name",
                                                   values="mean_return").dropna()
    if ev.empty:
        return
    m, s = ev.mean(axis=1), ev.std(axis=1, ddof=0)
    ax.plot(ev.index, m, label=f"{text} (n={ev.shape[1]})", color=colour, lw=1.4)
    ax.fill_between(ev.index, m - s, m + s, color=ax.lines[-1].get_color(), alpha=0.2)


def _finish(ax: plt.Axes, title: str) -> None:
    ax.set(title=title, xlabel="environment steps", ylabel="evaluation return")
    if ax.lines:
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no finished runs", ha="center", transform=ax.transAxes)


def curves(runs: pd.DataFrame, evals: pd.DataFrame, out: Path) -> list[Figure]:
    """Per algorithm: one panel per env, each variant against the base (Figures 4-6); per env:
    every row on one task (Figure 7a). Finished runs only."""
    done = runs[runs.status == "done"]
    envs, figs = sorted(done.env.unique()), []
    for algo in [a for a in LEARNERS if a in set(done.algo)]:
        fig, axes = plt.subplots(1, len(envs), figsize=(4.2 * len(envs), 3.4), squeeze=False)
        for ax, env in zip(axes[0], envs):
            for (variant, lab), g in done[(done.algo == algo) & (done.env == env)].groupby(
                    ["variant", "label"], sort=False):
                _band(ax, evals, list(g.name), lab, COLOURS.get(variant))
            _finish(ax, env)
        save(fig, out, f"curves_{algo}")
        figs.append((f"curves_{algo}", f"{algo.upper()}, each variant: mean ± std over "
                                       "seeds of the deterministic evaluation return"))
    for env in envs:
        fig, ax = plt.subplots(figsize=(6, 4))
        for lab, g in done[done.env == env].groupby("label", sort=False):
            _band(ax, evals, list(g.name), lab, None)
        _finish(ax, env)
        stem = f"all_{env.replace(':', '_').replace('/', '_')}"
        save(fig, out, stem)
        figs.append((stem, f"Every algorithm and variant on {env} (the paper's Figure 7a)"))
    return figs


def sampler_histogram(out: Path, size: int = 1000, draws: int = 200_000) -> list[Figure]:
    """Figure 2: where the linear sampler draws in a full buffer, against the uniform one."""
    from ermrl.replay.samplers import linear, uniform

    rng = np.random.default_rng(0)
    fig, ax = plt.subplots(figsize=(6, 3.6))
    bins = np.linspace(0, size, 41)
    for name, f in (("uniform", uniform), ("linear", linear)):
        age = f(size, draws, rng)
        ax.hist(size - 1 - age, bins=bins, density=True, histtype="step", lw=1.6, label=name)
    k = np.arange(size)  # age rank from the oldest
    ax.plot(k, (2 * k + 1) / size**2, "k--", lw=0.8, label="linear pmf (2k+1)/n²")
    ax.set(xlabel="buffer position (oldest 0 → newest)", ylabel="probability",
           title=f"Sampling {draws:,} indices from a buffer of {size}")
    ax.legend(fontsize=8)
    save(fig, out, "fig2_sampler")
    return [("fig2_sampler", "The linear (recency-weighted) sampler against the uniform one "
                             "(the paper's Figure 2); the dashed line is the exact pmf")]


def state_drift(runs: pd.DataFrame, out: Path, per_stage: int = 100) -> list[Figure]:
    """Figure 1: evaluation states at two training stages, coloured by Q, with the per-dimension
    shift of the mean in units of the pooled std. One figure per env, from the first finished
    run (DDPG first, as in the paper) that recorded two stages."""
    figs = []
    done = runs[runs.status == "done"].sort_values("order")
    for _, g in done.groupby("env"):
        for path in g.path:
            stages = sorted(Path(path, results.STATES).glob("step_*.npz"),
                            key=lambda p: int(p.stem.split("_")[1]))
            if len(stages) >= 2:
                figs.append(_drift_figure(Path(path), stages[0], stages[-1], out, per_stage))
                break
    return figs


def _drift_figure(run: Path, a: Path, b: Path, out: Path, per_stage: int) -> Figure:
    rng = np.random.default_rng(0)
    data = [np.load(p, allow_pickle=False) for p in (a, b)]
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for ax, d, tag in zip(axes[:2], data, "ab"):
        s, q = d["states"], d["q"]
        idx = rng.choice(len(s), size=min(per_stage, len(s)), replace=False)
        dims = np.arange(s.shape[1])
        for i in idx:
            ax.plot(dims, s[i], color=plt.cm.viridis((q[i] - q.min()) / (np.ptp(q) or 1)),
                    lw=0.6, alpha=0.6)
        sm = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(q.min(), q.max()))
        fig.colorbar(sm, ax=ax, label="Q(s, π(s))")
        ax.set(title=f"({tag}) states at step {int(d['step'])}", xlabel="state dimension",
               ylabel="value")
    sa, sb = data[0]["states"], data[1]["states"]
    pooled = np.sqrt(0.5 * (sa.var(0) + sb.var(0))) + 1e-8
    axes[2].bar(np.arange(sa.shape[1]), np.abs(sb.mean(0) - sa.mean(0)) / pooled)
    axes[2].set(title="shift of the mean (in pooled std)", xlabel="state dimension")
    stem = f"fig1_states_{run.name}"
    save(fig, out, stem)
    return stem, (f"State drift in {run.name} (the paper's Figure 1): {per_stage} evaluation "
                  f"states from each stage, coloured by the critic's value, and how far each "
                  "dimension's mean moved")


def intervals(agg: pd.DataFrame, out: Path) -> list[Figure]:
    if agg.empty:
        return []
    fig, ax = plt.subplots(figsize=(6, 0.5 * len(agg) + 1.2))
    y = np.arange(len(agg))[::-1]
    m, lo, hi = (agg[c].to_numpy(float) for c in ("iqm", "ci_low", "ci_high"))
    ax.errorbar(m, y, xerr=np.stack([m - lo, hi - m]), fmt="o", capsize=4)
    ax.set_yticks(y, agg.row)
    ax.set(xlabel="IQM of normalised final return (95% stratified bootstrap CI)")
    save(fig, out, "iqm")
    return [("iqm", "Interquartile mean over runs and tasks of the normalised final return, "
                    "with 95% stratified-bootstrap confidence intervals (rliable)")]
