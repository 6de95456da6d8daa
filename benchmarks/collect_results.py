"""Copy a sweep's evidence into the repository: each finished run's small files (config.json,
eval.csv, train.csv, DONE; no checkpoints or states, and its trained policy only with
`--with-policy`, about 0.3 MB a run) and the sweep's manifest, so that
`ermrl report benchmarks/results/<grid>` rebuilds the published tables, and the declared
analysis (analysis.json) that the report's verdicts follow. Unfinished runs are left out (the
manifest still lists them, so the report shows them as missing). config.json's `out`, a path of
the machine that made the run, becomes the run folder's name (`--strip-only DST` does that to
folders already committed; `--grid GRID.toml` writes that grid's declared analysis into DST, for a
folder whose sweep ran before grids had one).

    python benchmarks/collect_results.py /path/to/sweep-out benchmarks/results/<grid-name>
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from ermrl.core import results
from ermrl.core.folder import Folder
from ermrl.studies import analysis

FILES = (results.CONFIG, results.EVAL, results.TRAIN, results.DONE)
POLICY = "policy.safetensors"  # ermrl.training.policy.FILENAME, named here so no JAX is imported


def strip_paths(run: Path) -> bool:
    """config.json's `out` -> the run folder's name; True if it changed."""
    info = results.read_config(run)
    if info["config"].get("out") in (None, run.name):
        return False
    info["config"]["out"] = run.name
    Folder(run).write_json(results.CONFIG, info)
    return True


def collect(src: Path, dst: Path, with_policy: bool = False) -> int:
    n = 0
    files = (*FILES[:-1], POLICY, FILES[-1]) if with_policy else FILES
    for run in sorted(p for p in src.iterdir() if results.is_done(p)):
        out = dst / run.name
        out.mkdir(parents=True, exist_ok=True)
        for name in files:  # DONE last, as a run writes it
            if (run / name).is_file():
                shutil.copyfile(run / name, out / name)
        strip_paths(out)
        n += 1
    for name in (results.MANIFEST, analysis.FILE):
        if (src / name).is_file():
            shutil.copyfile(src / name, dst / name)
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("src", type=Path, nargs="?")
    ap.add_argument("dst", type=Path, nargs="?")
    ap.add_argument("--strip-only", type=Path, help="only strip the paths of this folder's runs")
    ap.add_argument("--with-policy", action="store_true",
                    help="copy each finished run's policy.safetensors too")
    ap.add_argument("--grid", type=Path, help="write this grid's [analysis] into DST (or into "
                    "the --strip-only folder)")
    a = ap.parse_args()
    if a.grid is not None:
        from ermrl.studies.grids import load_grid

        where = a.strip_only or a.dst
        analysis.write(where, load_grid(None, a.grid).analysis)
        print(f"{where / analysis.FILE}: the analysis of {a.grid}")
    if a.strip_only is not None:
        runs = [p for p in sorted(a.strip_only.iterdir()) if (p / results.CONFIG).is_file()]
        changed = sum(strip_paths(p) for p in runs)
        print(f"{changed} of {len(runs)} config.json files in {a.strip_only} had a machine path")
        return
    if a.src is None or a.dst is None:
        ap.error("give SRC and DST, or --strip-only DST")
    n = collect(a.src, a.dst, a.with_policy)
    size = sum(p.stat().st_size for p in a.dst.rglob("*") if p.is_file())
    print(f"{n} finished runs from {a.src} in {a.dst} ({size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
