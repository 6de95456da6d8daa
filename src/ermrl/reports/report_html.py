"""Writes a report folder: tables as Markdown/CSV/LaTeX, figures as PNG/SVG, report.md and one
self-contained report.html (figures embedded, so the file can be mailed or attached alone).
`make_report` is `ermrl report`. The computing lives in report.py, which imports nothing of this
module: one import, one way."""

from __future__ import annotations

import base64
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pandas as pd

from ermrl.core import results
from ermrl.core.config import RANDOM
from ermrl.core.errors import ConfigError, RunDirError
from ermrl.core.folder import Folder
from ermrl.reports import plots, plots_paper, report
from ermrl.reports import stats as stats_
from ermrl.reports.made_by import code_versions, cpu_kinds
from ermrl.reports.render import (
    html_text,
    latex_table,
    markdown_table,
    md_text,
    stem,
    table_section,
    text_section,
    write_csv,
    write_text,
)
from ermrl.reports.report_verdicts import Sections, pooled_sections, verdict_sections
from ermrl.studies import analysis as analysis_
from ermrl.studies.analysis import Analysis

METRICS = {"final": "final evaluation return", "mean_all": "mean over all evaluations"}
CSS = """body{font-family:system-ui,sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;
color:#222}table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;
padding:4px 10px;text-align:right}th:first-child,td:first-child{text-align:left}
img{max-width:100%;border:1px solid #eee}figure{margin:1.5em 0}figcaption{color:#555}
.note{color:#555;font-size:.9em}"""


def tables(runs: pd.DataFrame, sc: pd.DataFrame, out: Folder, paper: bool) -> list[dict[str, Any]]:
    """Table 1 twice (final, mean over all evaluations) and, optionally, beside the paper's."""
    shown = []
    for metric, what in METRICS.items():
        t = report.table1(runs, sc, metric)
        write_csv(t, out, f"table1_{metric}.csv", index=False)
        w = report.wide(t)
        caption = (f"Table 1 ({what}): mean ± std over seeds; the highest mean per column in "
                   "bold (a mean, not a verdict: see Verdicts)")
        write_text(out, f"table1_{metric}.md", markdown_table(w) + "\n")
        write_text(out, f"table1_{metric}.tex", latex_table(w, caption))
        shown.append(table_section(caption, w))
        if metric == "final" and not (seeds := report.by_seed(sc, metric)).empty:
            write_text(out, "final_by_seed.md", markdown_table(seeds) + "\n")
            shown.append(table_section("Final evaluation of each run, by seed", seeds))
        if paper and metric == "final" and (bp := report.beside_paper(t)) is not None:
            write_csv(bp, out, "table1_vs_paper.csv")
            title = ("Ours (final, v5 envs) beside the paper's Table 1 (v2 envs; the paper does not "
                     "say which statistic it reports)")
            shown.append(table_section(title, bp))
    return shown


def stats(sc: pd.DataFrame, out: Folder, reps: int, seed: int,
          against: str | None = None) -> tuple[Sections, pd.DataFrame]:
    if sc[sc.algo != RANDOM].empty:
        return [], pd.DataFrame()
    agg, poi = stats_.aggregates(sc, reps, seed, against)
    write_csv(agg, out, "iqm.csv", index=False)
    write_csv(poi, out, "probability_of_improvement.csv", index=False)
    fmt = lambda x: f"{x:.3f}"  # noqa: E731
    a = pd.DataFrame({"IQM": agg.iqm.map(fmt), "95% CI": [f"[{lo:.3f}, {hi:.3f}]" for lo, hi in
                                                          zip(agg.ci_low, agg.ci_high)],
                      "runs x tasks": [f"{r} x {t}" for r, t in zip(agg.runs, agg.tasks)]},
                     ).set_index(agg.row) if len(agg) else pd.DataFrame()
    zero = ("random policy" if (sc.algo == RANDOM).any()
            else "lowest run's final return, as there are no random-policy runs")
    title = (f"IQM of the normalised final return (0 = {zero}, 1 = best row's mean per env), "
             f"95% stratified-bootstrap CIs, {reps} replications (descriptive)")
    shown = [table_section(title, a) if len(a) else text_section(title, "(no finished runs)")]
    if len(poi):
        p = pd.DataFrame({"P(X > Y)": poi.p.map(fmt), "95% CI": [
            f"[{lo:.3f}, {hi:.3f}]" for lo, hi in zip(poi.ci_low, poi.ci_high)]}
        ).set_index(poi.comparison)
        shown.append(table_section("Probability of improvement (rliable; averaged over tasks; "
                                   "descriptive: no test, no correction, see the verdicts)", p))
    return shown, agg


def key_table(runs: pd.DataFrame, out: Folder) -> Sections:
    k = report.key_fractions(runs)
    if k.empty:
        return []
    write_csv(k, out, "key_fractions.csv", index=False)
    ms = lambda m, s: f"{m:.3f}" + ("" if pd.isna(s) else f" ± {s:.3f}")  # noqa: E731
    w = pd.DataFrame({
        "env": k.env, "flagged key (share of steps)": [
            ms(m, s) for m, s in zip(k.key_fraction_generated_mean, k.key_fraction_generated_std)],
        "key rows in batches": [
            ms(m, s) for m, s in zip(k.key_fraction_batch_mean, k.key_fraction_batch_std)],
        "runs": k.runs.astype(str)}).set_index(k.row)
    w = w.fillna("–").replace("nan", "–")
    title = ("Key transitions: share of steps AN2N flagged key and share of key-buffer rows in the "
             "minibatches (each run's mean after warm-up; mean ± std over seeds)")
    return [table_section(title, w)]


def clips(sc: pd.DataFrame, out: Folder, seconds: float) -> Sections:
    """Per env and row, the best seed's final policy filmed: an MP4 clip, or a filmstrip PNG
    where ffmpeg is missing; a row that cannot be filmed gets a note instead."""
    from ermrl.core.errors import ErmrlError
    from ermrl.training import video
    from ermrl.training.envs import imported_module
    from ermrl.training.policy import NumpyPolicy

    try:
        video.check_target(out / "probe.mp4")
        ext = "mp4"
    except ErmrlError:
        ext = "png"
    md, body = [], []
    learners = sc[sc.algo != RANDOM]
    for (lab, env), g in learners.groupby(["label", "env"], sort=False):
        best = g.loc[g["final"].idxmax()]
        name = stem(f"video_{lab}_{env}".lower().replace("+", "_"))
        what = f"{lab} on {env}: {best['name']} (final return {best['final']:.1f})"
        try:
            if (module := imported_module(env)) is not None:  # a folder's code: never imported
                raise ConfigError(f"its env would import the module {module!r}; ermrl report "
                                  f"never imports: film it with 'ermrl evaluate {best.path} "
                                  f"--video FILE --allow-import {module}'")
            config = results.read_config(Path(best.path))["config"]
            images, fps = video.frames(env, NumpyPolicy.load(Path(best.path)), 1, seconds, 1000,
                                       config.get("max_episode_steps"), size=320)
            if ext == "mp4":
                video.write(out, f"{name}.mp4", images, fps)
            else:
                video.filmstrip(out, f"{name}.png", images)
        except ErmrlError as e:
            md.append(f"- {md_text(what)}: not filmed ({md_text(e)})")
            body.append(f"<p class=note>{html_text(what)}: not filmed ({html_text(e)})</p>")
            continue
        data = base64.b64encode((out / f"{name}.{ext}").read_bytes()).decode()
        tag = (f'<video controls loop muted src="data:video/mp4;base64,{data}"></video>'
               if ext == "mp4" else f'<img alt="{name}.png" src="data:image/png;base64,{data}">')
        md.append(f"- [{md_text(what)}]({name}.{ext})")
        body.append(f"<figure>{tag}<figcaption>{html_text(what)}</figcaption></figure>")
    title = ("The best seed's final policy of each row, filmed" +
             ("" if ext == "mp4" else " (filmstrips: no ffmpeg here; pip install 'ermrl[video]')"))
    return [dict(title=title, md="\n".join(md), html="".join(body))]


def status_table(runs: pd.DataFrame, out: Folder, seeds: tuple[int, ...] = ()) -> dict[str, Any]:
    write_csv(runs.drop(columns=["order"]), out, "runs.csv", index=False)
    not_done = runs[runs.status != report.DONE]
    counts = runs.status.value_counts().to_dict()
    title = "Runs: " + ", ".join(f"{counts.get(k, 0)} {k}" for k in
                                 (report.DONE, report.UNFINISHED, report.MISSING, report.DAMAGED))
    code = f"{code_versions(runs)} {cpu_kinds(runs)}".strip()
    if seeds:  # a subset must say so where the tables start, or it reads as the whole folder
        code = (f"Seeds {', '.join(map(str, sorted(seeds)))} only (--seeds): the folder's runs "
                f"of other seeds are left out of every table and test. {code}").strip()
    if not_done.empty:
        return text_section(title, f"Every run is finished. {code}")
    w = pd.DataFrame({"status": not_done.status, "progress": [
        f"{r.last_step}/{r.total_steps}" if r.status == report.UNFINISHED else r.reason or "–"
        for r in not_done.itertuples()]}).set_index(not_done.name)
    return table_section(title + " (not finished runs are listed, and left out of the tables)", w,
                         code)


def cost_table(runs: pd.DataFrame, out: Folder) -> Sections:
    """What each arm's finished runs cost (config.json's `usage`), and on how many CPU kinds
    they ran: an arm whose runs all fell on one kind of machine says so here."""
    done = runs[(runs.status == report.DONE) & (runs.algo != RANDOM)]
    if "hours" not in done or done.hours.isna().all():
        return []
    rows = []
    for lab, g in done.groupby("label", sort=False):
        h = g.hours.dropna()
        rows.append(dict(arm=lab, runs=f"{len(h)} of {len(g)}",
                         hours=f"{h.median():.2f} ({h.min():.2f}-{h.max():.2f})",
                         peak=f"{g.peak_mib.max():.0f}",
                         cpus=str(len({k for c in g.cpu for k in str(c).split(",")}))))
    w = pd.DataFrame(rows).set_index("arm")
    w.columns = ["runs with a record", "wall hours, median (range)", "peak memory, MiB",
                 "CPU kinds"]
    write_csv(w, out, "cost.csv")
    title = "What the finished runs cost, per arm (wall time summed over a run's sessions)"
    return [table_section(title, w)]


def write_report(args: Any, out: Folder, runs: pd.DataFrame, evals: pd.DataFrame,
                 plan: Analysis) -> Path:
    status = status_table(runs, out, args.seeds)
    planned = report.planned_seeds(runs)  # a damaged run is still one the plan asked for
    runs = runs[runs.status != report.DAMAGED]  # listed with their reason, shown nowhere else
    if runs.empty:  # every folder is damaged: the status table says why, there is nothing else
        return _page(args, out, [status], [])
    sc = report.scores(runs, evals)
    sections = [status, *cost_table(runs, out), *tables(runs, sc, out, args.paper)]
    if not sc[sc.algo != RANDOM].empty:
        sections += verdict_sections(planned, sc, evals, out, plan, args.against, args.seed)
        if plan.pooled is not None:
            sections += pooled_sections(planned, sc, evals, out, plan, args.seed,
                                        bool(args.seeds), bool(runs.listed.any()))
    stat_sections, agg = stats(sc, out, args.reps, args.seed, args.against)
    sections += stat_sections + key_table(runs, out)
    if getattr(args, "videos", False):
        sections += clips(sc, out, args.video_seconds)
    paper = report.paper_table() if args.paper else None
    figs = (plots.curves(runs, evals, out, paper) + plots.key_shares(runs, out)
            + plots.intervals(agg, out)
            + plots_paper.state_drift(runs, out) + plots_paper.sampler_histogram(out))
    return _page(args, out, sections, figs)


def _page(args: Any, out: Folder, sections: Sections, figs: list[plots.Figure]) -> Path:
    """report.md and the self-contained report.html from the sections and figures."""
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    src = html_text(args.runs_dir)
    md = [f"# ermrl report: {md_text(args.runs_dir)}", f"_{stamp}_", ""]
    body = [f"<h1>ermrl report</h1><p class=note>{src}, {stamp}. Tables: final = the last "
            "evaluation; mean over all = the mean of every evaluation of a run; n/m = n of m "
            "seeds finished.</p>"]
    for s in sections:
        md += [f"## {md_text(s['title'])}", "", s["md"], ""]
        body.append(f"<h2>{html_text(s['title'])}</h2>{s['html']}")
    body.append("<h2>Figures</h2>")
    for name, caption in figs:  # plots.py names its files with render.stem
        md += [f"![{md_text(caption)}]({name}.png)", "",
               f"_{md_text(caption)}_ ([svg]({name}.svg))", ""]
        data = base64.b64encode((out / f"{name}.png").read_bytes()).decode()
        n = html_text(name)
        body.append(f'<figure id="{n}"><img alt="{n}.png" src="data:image/png;base64,'
                    f'{data}"><figcaption>{html_text(caption)} (<a href="{n}.svg">'
                    f"{n}.svg</a>)</figcaption></figure>")
    write_text(out, "report.md", "\n".join(md))
    page = (f"<!doctype html><html><head><meta charset=utf-8><title>ermrl report</title>"
            f"<style>{CSS}</style></head><body>{''.join(body)}</body></html>")
    write_text(out, "report.html", page)
    return out / "report.html"


def make_report(args: report.ReportArgs) -> int:
    if args.reps < 100:
        raise RunDirError(f"--reps must be >= 100 for a usable interval, got {args.reps}")
    if args.video_seconds <= 0:
        raise ConfigError(f"--video-seconds must be positive, got {args.video_seconds}")
    if not 0 <= args.seed < 2**32:
        raise ConfigError(f"--seed must be in [0, 2**32 - 1] (numpy's seed range), got {args.seed}")
    out = Folder(args.out) if args.out else Folder(args.runs_dir).sub("report")
    runs, evals = report.load_runs(args.runs_dir)
    if args.seeds:
        if missing := sorted(set(args.seeds) - set(runs.seed)):
            raise ConfigError(f"--seeds: no run of seed {', '.join(map(str, missing))} under "
                              f"'{args.runs_dir}'; its seeds are "
                              f"{', '.join(map(str, sorted(set(runs.seed) - {-1})))}")
        runs = runs[runs.seed.isin(args.seeds)].reset_index(drop=True)
        evals = evals[evals.name.isin(runs.name)]
    plan = (analysis_.read(args.analysis) if args.analysis is not None
            else analysis_.for_folder(args.runs_dir))
    if args.against is not None and args.against not in set(runs.variant):
        shown = ", ".join(sorted(set(runs.variant) - {RANDOM}))
        raise ConfigError(f"--against '{args.against}': no run of that variant under "
                          f"'{args.runs_dir}'; the variants there are {shown}")
    if out.exists():  # a link anywhere in it is refused before the first file is written
        out.check_tree()
    path = write_report(args, out.make(), runs, evals, plan)
    n = runs.status.value_counts()
    damaged = n.get(report.DAMAGED, 0)
    print(f"report: {path}  ({n.get(report.DONE, 0)} runs done, "
          f"{n.get(report.UNFINISHED, 0)} unfinished, {n.get(report.MISSING, 0)} missing"
          + (f", {damaged} damaged" if damaged else "") + ")")
    for r in runs[runs.status == report.DAMAGED].itertuples():
        print(f"  damaged {r.path}: {r.reason}")
    return 0
