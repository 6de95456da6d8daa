"""`ermrl report RUNS_DIR`: Table 1, rliable aggregates, the paper's figures and one report.html.

Reads run folders only (config.json, eval.csv, DONE, states/) and the sweep's manifest; never
imports JAX, so it starts fast on a laptop that holds nothing but the results.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
import tyro

from ermrl.core import reading, results
from ermrl.core.config import LEARNERS, RANDOM, VARIANTS, kind_name
from ermrl.core.damage import damage, manifest_damage
from ermrl.core.errors import RunDirError
from ermrl.core.provenance import code_id, cpu_features
from ermrl.reports.render import Strong

ALGO_ORDER = (RANDOM, *LEARNERS)
DONE, UNFINISHED, MISSING, DAMAGED = "done", "unfinished", "missing", "damaged"
UNKNOWN = "unknown"  # the code of a run made before config.json recorded its hash


@dataclass(frozen=True)
class ReportArgs:
    """Tables (Markdown, CSV, LaTeX), confidence intervals, learning curves and report.html from
    a folder of run folders (a sweep's --out)."""

    runs_dir: tyro.conf.Positional[Path]
    """Folder that holds the run folders (searched recursively)."""
    out: Path | None = None
    """Where the report goes; default RUNS_DIR/report."""
    paper: bool = True
    """Show the paper's own Table 1 (v2 envs) beside ours."""
    reps: int = 2000
    """Bootstrap replications of the confidence intervals."""
    seed: int = 0
    """Seed of the bootstrap, so a report is reproducible."""
    against: str | None = None
    """Also compare every row with this variant of its algorithm (e.g. 'erm'): P(row > it) and
    the pairs 'row > it' added to the verdicts' family."""
    analysis: Path | None = None
    """The declared analysis to judge by (an analysis.json, or a grid file's [analysis] table);
    default: RUNS_DIR/analysis.json, which the sweep wrote, else the defaults (labelled not
    declared in advance)."""
    videos: bool = False
    """Film the best seed's final policy of every row on every env into the report (MP4 needs
    the 'video' extra; a filmstrip PNG without it)."""
    video_seconds: float = 5.0
    """Length of each clip with --videos."""
    seeds: tuple[int, ...] = ()
    """Only these seeds (e.g. a declared secondary analysis on the new seeds); default all. The
    status section says so, and the planned seeds the verdicts count become these."""


def label(algo: str, variant: str) -> str:
    if algo == RANDOM:
        return "Random"
    return algo.upper() + ("" if variant == "base" else f"+{variant.upper()}")


# -- loading -----------------------------------------------------------------------------------
def find_runs(root: Path) -> list[Path]:
    return sorted(p.parent for p in root.rglob(results.CONFIG)
                  if not any(part.startswith("_") for part in p.relative_to(root).parts[:-1]))


def load_runs(root: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(runs, evals): one row per run (status done/unfinished/missing) and one per evaluation."""
    root = Path(root)
    if not root.is_dir():
        raise RunDirError(f"'{root}' is not a folder of runs")
    runs, evals = [], []
    raw = results.read_json(root / results.MANIFEST) if (root / results.MANIFEST).is_file() else {}
    if raw and (why := manifest_damage(raw)) is not None:
        raise RunDirError(f"'{root / results.MANIFEST}' is not a sweep's manifest ({why}); "
                          "move it away to report the folder's runs without it")
    manifest = raw["runs"] if raw else {}
    for d in find_runs(root):
        if (why := damage(d)) is not None:  # what it was, where the sweep's manifest says
            m = manifest.get(d.name, dict(algo="?", variant="?", env="?", seed=-1, total_steps=0))
            m = {**m, "algo": kind_name(m["algo"])}
            runs.append(dict(name=d.name, **m, status=DAMAGED, last_step=0, path=str(d),
                             reason=why, listed=d.name in manifest))
            continue
        info = results.read_config(d)
        c = info["config"]
        name = info.get("name") or d.name
        variant = info.get("variant") or (RANDOM if c["algo"] == RANDOM else "base")
        ev = _read_eval(d / results.EVAL)
        last = int(ev["step"].iloc[-1]) if len(ev) else 0
        status = DONE if results.is_done(d) else UNFINISHED
        made = [info, *({"provenance": r} for r in info.get("resumes", []))]  # start, resumes
        # an algorithm from someone's package is named as its folders are (never imported)
        runs.append(dict(name=name, algo=kind_name(c["algo"]), variant=variant, env=c["env"],
                         seed=c.get("seed", 0), total_steps=c.get("total_steps", 0), status=status,
                         last_step=last, path=str(d), reason="", listed=name in manifest,
                         code=",".join(dict.fromkeys(code_id(m) or UNKNOWN for m in made)),
                         cpu=",".join(dict.fromkeys(cpu_features(m) or UNKNOWN for m in made)),
                         **dict(zip(("hours", "peak_mib"), results.usage_totals(info),
                                    strict=True))))
        if len(ev):
            evals.append(ev[["step", "mean_return"]].assign(name=name))
    seen = {r["name"] for r in runs}
    for name, m in manifest.items():
        if name not in seen:
            runs.append(dict(name=name, **{**m, "algo": kind_name(m["algo"])}, status=MISSING,
                             last_step=0, path="", reason="", listed=True))
    if not runs:
        raise RunDirError(f"no ermrl runs under '{root}' (no */{results.CONFIG}); run "
                          "'ermrl sweep' or 'ermrl train' first")
    df = pd.DataFrame(runs)
    same = ["algo", "variant", "env", "seed"]
    twice = df[(df.status != DAMAGED) & df.duplicated(same, keep=False)]
    if len(twice):  # name two copies of one run, not the first copies of two runs
        a, b = twice.sort_values(same, kind="stable").path.iloc[:2]
        raise RunDirError(f"'{root}' holds the same run twice ('{a}' and '{b}'); report one "
                          "folder of runs at a time, or move one of them away")
    df["label"] = [label(a, v) for a, v in zip(df.algo, df.variant)]
    variants = list(VARIANTS)  # base, the paper's method, then the baselines
    df["order"] = [(ALGO_ORDER.index(a) if a in ALGO_ORDER else 9,
                    variants.index(v) if v in variants else len(variants), v)
                   for a, v in zip(df.algo, df.variant)]
    ev = (pd.concat(evals) if evals else pd.DataFrame(columns=["step", "mean_return", "name"]))
    return df.sort_values(["order", "env", "seed"]).reset_index(drop=True), ev


def planned_seeds(runs: pd.DataFrame) -> dict[tuple[str, str, str], tuple[int, ...]]:
    """The seeds the plan asked of each (algo, env, variant): the sweep's manifest's for an arm it
    lists (its missing and damaged runs included, a folder added by hand not), else the seeds of
    the arm's folders. A staged analysis takes each stage's seeds from these."""
    keys = list(zip(runs.algo, runs.env, runs.variant))
    listed = {k for k, on in zip(keys, runs.listed) if on}
    keep = [(on or k not in listed) and k[0] != "?" for k, on in zip(keys, runs.listed)]
    return {k: tuple(sorted(set(g.seed.astype(int))))
            for k, g in runs[keep].groupby(["algo", "env", "variant"])}


def _read_eval(path: Path) -> pd.DataFrame:
    """An eval.csv without the partial last row a killed, unfinished run may have left."""
    if not 0 < (reading.regular_size(path) or 0) <= reading.CSV_LIMIT:
        return pd.DataFrame()
    ev = pd.read_csv(path, on_bad_lines="skip")
    if not {"step", "mean_return"} <= set(ev.columns):
        return pd.DataFrame()
    ev = ev[pd.to_numeric(ev["step"], errors="coerce").notna()]
    return ev.astype({"step": int, "mean_return": float})


def scores(runs: pd.DataFrame, evals: pd.DataFrame) -> pd.DataFrame:
    """Per finished run: the final evaluation return and the mean over all its evaluations."""
    done = runs[runs.status == DONE]
    g = evals[evals.name.isin(done.name)].sort_values("step").groupby("name")["mean_return"]
    s = pd.DataFrame({"final": g.last(), "mean_all": g.mean()})
    return done.merge(s, left_on="name", right_index=True)


# -- Table 1 -----------------------------------------------------------------------------------
def _num(x: float, like: float | None = None) -> str:
    """Whole numbers for returns of 100 and more, one decimal below; a std takes its mean's."""
    if not math.isfinite(x):
        return "–"
    ref = x if like is None or not math.isfinite(like) else like
    return f"{x:.0f}" if abs(ref) >= 100 else f"{x:.1f}"


def table1(runs: pd.DataFrame, sc: pd.DataFrame, metric: str) -> pd.DataFrame:
    """Long form: row label, env, mean, std (over seeds, ddof=1), n done, n expected, best."""
    rows = []
    for (lab, env), grp in runs.groupby(["label", "env"], sort=False):
        vals = sc[(sc.label == lab) & (sc.env == env)][metric].to_numpy(float)
        rows.append(dict(row=lab, env=env, mean=vals.mean() if len(vals) else np.nan,
                         std=vals.std(ddof=1) if len(vals) > 1 else np.nan, n_done=len(vals),
                         n_expected=len(grp), order=grp.order.iloc[0]))
    t = pd.DataFrame(rows)
    best = t["mean"].where(t.row != "Random").groupby(t.env).transform("max")
    t["best"] = (t.row != "Random") & np.isclose(t["mean"], best) & t["mean"].notna()
    return t.sort_values(["order", "env"]).drop(columns="order").reset_index(drop=True)


def cell(r: pd.Series) -> str | Strong:
    """A Table 1 cell: mean ± std, the highest mean of its column marked (render.Strong), and
    n/m where only n of m seeds finished."""
    if r.n_done == 0:
        return "not run" if r.n_expected else "–"
    text = _num(r["mean"]) + ("" if math.isnan(r["std"]) else f" ± {_num(r['std'], r['mean'])}")
    tail = "" if r.n_done == r.n_expected else f" ({r.n_done}/{r.n_expected})"
    return Strong(text, tail) if r.best else text + tail


def wide(t: pd.DataFrame) -> pd.DataFrame:
    t = t.assign(text=[cell(r) for _, r in t.iterrows()])
    w = t.pivot(index="row", columns="env", values="text").fillna("–")
    return w.loc[list(dict.fromkeys(t.row))]


def by_seed(sc: pd.DataFrame, metric: str) -> pd.DataFrame:
    """Each finished run's score, a row per (env, Table 1 row) and a column per seed. Runs of
    one seed start from the same networks and env seeds; their noise and batches differ."""
    if sc.empty:
        return pd.DataFrame()
    t = sc.assign(text=[_num(x) for x in sc[metric]], key=[f"{e} / {lab}" for e, lab
                                                         in zip(sc.env, sc.label)])
    w = t.pivot(index="key", columns="seed", values="text").fillna("")
    w.columns = [f"seed {c}" for c in w.columns]
    return w.loc[list(dict.fromkeys(t.sort_values(["env", "order"]).key))]


def paper_table() -> pd.DataFrame:
    """The paper's Table 1 (v2 envs), shipped as data: row, env, mean, std."""
    text = resources.files("ermrl.data").joinpath("paper_table1.csv").read_text()
    from io import StringIO

    return pd.read_csv(StringIO(text), comment="#")


def task(envs: pd.Series) -> pd.Series:
    """Env ids without their version ('HalfCheetah-v5' -> 'HalfCheetah'): how ours meet the
    paper's -v2 ones."""
    return envs.str.replace(r"-v\d+$", "", regex=True)


def beside_paper(t: pd.DataFrame) -> pd.DataFrame | None:
    """Our final-return cells next to the paper's, matched on the env's name without version."""
    p = paper_table()
    p["base"] = task(p.env)
    ours = t.assign(base=task(t.env))
    m = ours.merge(p, on=["row", "base"], how="inner", suffixes=("", "_paper"))
    if m.empty:
        return None
    m["ours"] = [str(cell(r)) for _, r in m.iterrows()]  # unmarked beside the paper
    m["paper"] = [f"{r.mean_paper:.0f} ± {r.std_paper:.0f}" for _, r in m.iterrows()]
    out = m.pivot(index="row", columns="base", values=["ours", "paper"]).swaplevel(axis=1)
    out = out.sort_index(axis=1, level=0)
    out.columns = [f"{env} {who}" for env, who in out.columns]
    return out.loc[[r for r in dict.fromkeys(m.row)]].fillna("–")


KEY_COLUMNS = ("key_fraction_generated", "key_fraction_batch")


def read_train(run: Path, warn: bool = False) -> pd.DataFrame | None:
    """A run's train.csv, or None where it is missing or cannot be read (then, with `warn`, one
    line on stderr: the figures and the key table leave that run out, nothing else needs it)."""
    path = run / results.TRAIN
    size = reading.regular_size(path)
    if size is None:  # missing, or a FIFO or a device: nothing to read
        return None
    try:
        if size > reading.CSV_LIMIT:
            raise ValueError(f"larger than {reading.CSV_LIMIT // 2**20} MiB")
        t = pd.read_csv(path)
    except (ValueError, UnicodeDecodeError) as e:  # pandas' EmptyData and Parser errors too
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
    else:
        if "step" in t.columns:
            return t
        why = "no 'step' column"
    if warn:
        print(f"report: left out {path}: {why}", file=sys.stderr)
    return None


def key_fractions(runs: pd.DataFrame) -> pd.DataFrame:
    """Per row and env, over the finished runs that log them: the share of steps flagged key and
    the share of key transitions in the minibatches, each run's mean over its train.csv rows
    after warm-up, then mean ± std over seeds."""
    rows = []
    for r in runs[runs.status == DONE].itertuples():
        t = read_train(Path(r.path), warn=True)
        if t is None or not set(KEY_COLUMNS) & set(t.columns):
            continue
        warmup = results.read_config(Path(r.path))["config"].get("warmup_steps", 0)
        learning = t[t.step > warmup]
        rows.append(dict(row=r.label, env=r.env, order=r.order, **{
            c: float(learning[c].mean()) if c in t else np.nan for c in KEY_COLUMNS}))
    if not rows:
        return pd.DataFrame()
    k = pd.DataFrame(rows)
    g = k.groupby(["row", "env"], sort=False)
    out = g[list(KEY_COLUMNS)].agg(["mean", "std"])
    out.columns = [f"{c}_{s}" for c, s in out.columns]
    out["runs"] = g.size()
    out["order"] = g.order.first()
    return out.reset_index().sort_values(["order", "env"]).drop(columns="order")
