"""Rebuild every results table the docs show from the committed run folders, and compare.

Each entry below is a docs section (doc_tables.py's sense: its header line to the next heading),
the committed folder its tables come from and the `ermrl report` options that made them. This
runs each report into a temporary folder and checks the section's tables against it, table by
table; the exit code is 1 if any section differs. About 5-10 s of one core per report.

    python benchmarks/check_docs.py            # every section
    python benchmarks/check_docs.py hopper15   # the entries whose name contains 'hopper15'
    python benchmarks/check_docs.py td3-1m     # replication.md's TD3 stages
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HOPPER_NEW_SEEDS = ["--seeds", *map(str, range(25, 71, 5))]

# name: (doc, section header, results folder, report options, doc_tables options)
SECTIONS: dict[str, tuple[str, str, str, list[str], list[str]]] = {
    "ablation-halfcheetah": ("docs/ablation.md", "## Results: HalfCheetah-v5",
                             "ablation-sac-100k", ["--against", "erm", "--no-paper"], []),
    "ablation-hopper": ("docs/ablation.md", "## Results: Hopper-v5",
                        "ablation-sac-100k-hopper", ["--against", "erm", "--no-paper"], []),
    "hopper15": ("docs/ablation.md", "### Hopper-v5 at 15 seeds (issue 29)",
                 "ablation-sac-100k-hopper15", ["--no-paper"], []),
    "hopper15-seeds-25-70": ("docs/ablation.md",
                             "### Hopper-v5 at 15 seeds: seeds 25-70 only, the secondary analysis",
                             "ablation-sac-100k-hopper15", ["--no-paper", *HOPPER_NEW_SEEDS],
                             ["--only", "Verdicts"]),
    "paper4": ("docs/ablation.md", "## Results: Walker2d-v5 and Swimmer-v5", "paper4-100k",
               ["--no-paper"], []),
    "replays-hopper": ("docs/experiments.md", "## Results: replay schemes side by side, Hopper-v5, "
                       "30k steps", "replays-hopper", ["--no-paper"],
                       ["--only", "Table 1", "--only", "Final", "--only", "Verdicts", "--only",
                        "IQM", "--only", "Probability"]),
    "td3-1m-stage1": ("docs/replication.md", "### TD3 on HalfCheetah-v5 at 1M steps: stage 1 "
                      "(seeds 0, 5, 10, 15, 20), finished 2026-12-20 14:26 UTC",
                      "paper-td3-halfcheetah-1m", ["--seeds", *map(str, range(0, 21, 5))],
                      ["--only", "Verdicts"]),
    "td3-1m-stage2": ("docs/replication.md", "### TD3 on HalfCheetah-v5 at 1M steps: stage 2, "
                      "the design's last look (seeds 0-45, ten a side), finished 2026-12-20 "
                      "23:44 UTC", "paper-td3-halfcheetah-1m", [], ["--only", "Verdicts"]),
    "td3-1m-stage2-descriptive": ("docs/replication.md", "#### Stage 2's other tables and "
                                  "figures (descriptive: no test beyond the verdict above)",
                                  "paper-td3-halfcheetah-1m", [],
                                  ["--only", "Final", "--only", "Ours", "--only", "Key"]),
}


def main(argv: list[str]) -> int:
    chosen = {k: v for k, v in SECTIONS.items() if not argv or any(a in k for a in argv)}
    if not chosen:
        print(f"check_docs: no section named like {' '.join(argv)}; the sections are "
              f"{', '.join(SECTIONS)}")
        return 2
    bad = 0
    ermrl = Path(sys.executable).with_name("ermrl")
    with tempfile.TemporaryDirectory() as tmp:
        for name, (doc, header, folder, report_opts, table_opts) in chosen.items():
            out = Path(tmp) / name
            subprocess.run([str(ermrl), "report", str(ROOT / "benchmarks/results" / folder),
                            *report_opts, "--out", str(out)], check=True, capture_output=True)
            r = subprocess.run([sys.executable, str(ROOT / "benchmarks/doc_tables.py"),
                                str(ROOT / doc), header, str(out), *table_opts],
                               capture_output=True, text=True)
            print(f"{name:22s} {doc} '{header}': {r.stdout.strip()}")
            bad += r.returncode != 0
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
