"""Copy a sweep's evidence into the repository: each finished run's small files (config.json,
eval.csv, train.csv, DONE; no checkpoints, policies or states) and the sweep's manifest, so that
`ermrl report benchmarks/results/<grid>` rebuilds the published tables. Unfinished runs are left
out (the manifest still lists them, so the report shows them as missing).

    python benchmarks/collect_results.py /path/to/sweep-out benchmarks/results/<grid-name>
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from ermrl import results

FILES = (results.CONFIG, results.EVAL, results.TRAIN, results.DONE)


def collect(src: Path, dst: Path) -> int:
    n = 0
    for run in sorted(p for p in src.iterdir() if results.is_done(p)):
        out = dst / run.name
        out.mkdir(parents=True, exist_ok=True)
        for name in FILES:  # DONE last, as a run writes it
            if (run / name).is_file():
                shutil.copyfile(run / name, out / name)
        n += 1
    if (src / results.MANIFEST).is_file():
        shutil.copyfile(src / results.MANIFEST, dst / results.MANIFEST)
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("src", type=Path)
    ap.add_argument("dst", type=Path)
    a = ap.parse_args()
    n = collect(a.src, a.dst)
    size = sum(p.stat().st_size for p in a.dst.rglob("*") if p.is_file())
    print(f"{n} finished runs from {a.src} in {a.dst} ({size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
