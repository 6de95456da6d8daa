"""The paper's diagnostic figures, each saved as PNG and SVG through plots.save: Figure 1 (state
drift between two training stages, from a run's recorded states) and Figure 2 (the linear
sampler against the uniform one). Each function returns [(stem, caption)].
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ermrl.core import reading, results
from ermrl.core.folder import Folder
from ermrl.reports.plots import Figure, plt, save
from ermrl.reports.render import stem


def sampler_histogram(out: Folder, size: int = 1000, draws: int = 200_000) -> list[Figure]:
    """Figure 2: where the linear sampler draws in a full buffer, against the uniform one."""
    from ermrl.replay.samplers import linear, uniform

    rng = np.random.default_rng(0)
    fig, ax = plt.subplots(figsize=(6, 3.6))
    bins = np.linspace(0, size, 41)
    for name, f in (("uniform", uniform), ("linear", linear)):
        age = f(size, draws, rng)
        ax.hist(size - 1 - age, bins=bins.tolist(), density=True, histtype="step", lw=1.6, label=name)
    k = np.arange(size)  # age rank from the oldest
    ax.plot(k, (2 * k + 1) / size**2, "k--", lw=0.8, label="linear pmf (2k+1)/n²")
    ax.set(xlabel="buffer position (oldest 0 → newest)", ylabel="probability",
           title=f"Sampling {draws:,} indices from a buffer of {size}")
    ax.legend(fontsize=8)
    save(fig, out, "fig2_sampler")
    return [("fig2_sampler", "The linear (recency-weighted) sampler against the uniform one "
                             "(the paper's Figure 2); the dashed line is the exact pmf")]


def state_drift(runs: pd.DataFrame, out: Folder, per_stage: int = 100) -> list[Figure]:
    """Figure 1: evaluation states at two training stages, coloured by Q, with the per-dimension
    shift of the mean in units of the pooled std. One figure per env, from the first finished
    run (DDPG first, as in the paper) that recorded two stages."""
    figs = []
    done = runs[runs.status == "done"].sort_values("order")
    for _, g in done.groupby("env"):
        for path in g.path:
            stages = sorted((p for p in Path(path, results.STATES).glob("step_*.npz")
                             if p.stem[5:].isdigit()  # step_x.npz is nobody's stage
                             and reading.regular_size(p) is not None),
                            key=lambda p: int(p.stem[5:]))
            ends = (stages[0], stages[-1]) if len(stages) >= 2 else ()
            data = [d for p in ends if (d := _stage(p)) is not None]
            if len(data) == 2:
                figs.append(_drift_figure(Path(path), data, out, per_stage))
                break
    return figs


def _stage(path: Path) -> dict[str, np.ndarray] | None:
    """A states/step_<t>.npz as record_states writes it, or None with one line on stderr (the
    figure then comes from another run, or is left out)."""
    import sys
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as f:
            d = {k: np.asarray(f[k]) for k in ("step", "states", "q")}
        ok = (d["states"].ndim == 2 and d["q"].shape == d["states"].shape[:1]
              and len(d["q"]) > 0 and d["step"].shape == () and
              all(np.issubdtype(d[k].dtype, np.number) for k in d))
        if ok:
            return d
        why = "not the arrays record_states writes"
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        why = f"unreadable ({type(e).__name__})"
    print(f"report: left out {path}: {why}", file=sys.stderr)
    return None


def _drift_figure(run: Path, data: list[dict[str, np.ndarray]], out: Folder,
                  per_stage: int) -> Figure:
    rng = np.random.default_rng(0)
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
    name = stem(f"fig1_states_{run.name}")
    save(fig, out, name)
    return name, (f"State drift in {run.name} (the paper's Figure 1): {per_stage} evaluation "
                  f"states from each stage, coloured by the critic's value, and how far each "
                  "dimension's mean moved")
