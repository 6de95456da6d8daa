"""Do two commits train alike, byte for byte? For refactors that must not change the math.

Checks out each commit into a temporary worktree and runs the same short runs with each, in this
venv (the worktree's src/ goes first on PYTHONPATH), on this machine: every algorithm with every
replay and exploration, resume included, and a checkpoint written by BEFORE resumed by AFTER
(`td3-erm-hopper-across`, against BEFORE's uninterrupted run: Hopper's episodes end between
train.csv rows, so the checkpoint holds a partly gathered row). Compares eval.csv and train.csv
(less steps_per_sec).
Not golden files in the tests: another CPU may round differently, the same one does not.

    python benchmarks/same_results.py BEFORE [AFTER]    # AFTER: the working tree
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
EXE = [sys.executable, "-m", "ermrl.cli"]
SHORT = ["--total-steps", "1200", "--warmup-steps", "300", "--eval-every", "400",
         "--eval-episodes", "2", "--hidden-sizes", "32", "32", "--log-every", "200",
         "--no-progress"]
RUNS = {  # name: extra flags (env Pendulum-v1 unless given)
    "ddpg-base": ["--algo", "ddpg"],
    "td3-erm": ["--algo", "td3", "--erm"],
    "sac-erm": ["--algo", "sac", "--erm"],
    "sac-erm-var": ["--algo", "sac", "--erm", "--an2n.sac-scale-target", "variance"],
    "td3-linear": ["--algo", "td3", "--replay", "linear"],
    "sac-an2n": ["--algo", "sac", "--explore", "an2n"],
    "td3-per": ["--algo", "td3", "--replay", "per"],
    "sac-lap": ["--algo", "sac", "--replay", "lap"],
    "ddpg-pal": ["--algo", "ddpg", "--replay", "pal"],
    "td3-ere": ["--algo", "td3", "--replay", "ere", "--ere.c-min", "100"],
    "sac-cer": ["--algo", "sac", "--replay", "cer"],
    "td3-erm-hopper": ["--algo", "td3", "--erm", "--env", "Hopper-v5"],
    "td3-erm-per": ["--algo", "td3", "--erm", "--erm.within-buffer", "per"],
    "sac-fixed-alpha": ["--algo", "sac", "--sac.alpha", "0.2"],
    "random": ["--algo", "random"],
}


def without_speed(path: Path) -> list[list[str]]:
    rows = [line.split(",") for line in path.read_text().splitlines()]
    if not rows or "steps_per_sec" not in rows[0]:
        return rows
    col = rows[0].index("steps_per_sec")
    return [r[:col] + r[col + 1:] for r in rows]


def differing(b: Path, f: Path) -> str:
    """Which files and columns differ, to tell a changed diagnostic from changed training."""
    out = []
    for n in ("eval.csv", "train.csv"):
        x, y = without_speed(b / n), without_speed(f / n)
        if x == y:
            continue
        if not x or not y or x[0] != y[0] or len(x) != len(y):
            out.append(f"{n}: header or length")
            continue
        cols = [c for i, c in enumerate(x[0]) if any(r[i] != s[i] for r, s in zip(x, y))]
        out.append(f"{n}: {', '.join(cols)}")
    return "  (" + "; ".join(out) + ")"


def train_all(src: Path, out: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(src / "src")}
    env.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    for name, flags in RUNS.items():
        args = ["train", *SHORT, *(["--env", "Pendulum-v1"] if "--env" not in flags else []),
                *flags, "--out", str(out / name)]
        subprocess.run([*EXE, *args], env=env, check=True, capture_output=True)
    # a stopped-and-resumed run: its last checkpoint (kept) resumed after the fact
    cut = out / "td3-erm-resumed"
    subprocess.run([*EXE, "train", *SHORT, "--env", "Pendulum-v1", "--algo", "td3", "--erm",
                    "--checkpoint-every", "500", "--keep-checkpoint", "--out", str(cut)],
                   env=env, check=True, capture_output=True)
    (cut / "DONE").unlink()
    subprocess.run([*EXE, "resume", str(cut)], env=env, check=True, capture_output=True)


def across(before: Path, after: Path, out: Path) -> None:
    """BEFORE trains and keeps its last checkpoint; AFTER resumes from it."""
    cut = out / "td3-erm-hopper-across"
    flags = ["train", *SHORT, "--algo", "td3", "--erm", "--env", "Hopper-v5",
             "--checkpoint-every", "500", "--keep-checkpoint", "--out", str(cut)]
    for tree, args in ((before, flags), (after, ["resume", str(cut)])):
        env = {**os.environ, "PYTHONPATH": str(tree / "src")}
        env.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false "
                                    "intra_op_parallelism_threads=1")
        subprocess.run([*EXE, *args], env=env, check=True, capture_output=True)
        (cut / "DONE").unlink(missing_ok=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("before")
    ap.add_argument("after", nargs="?", help="a commit; default the working tree")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        trees = {}
        for label, rev in (("before", a.before), ("after", a.after)):
            if rev is None:
                trees[label] = REPO
                continue
            trees[label] = Path(tmp, label)
            subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(trees[label]),
                            rev], check=True, capture_output=True)
        try:
            for label, tree in trees.items():
                train_all(tree, Path(tmp, f"runs-{label}"))
            across(trees["before"], trees["after"], Path(tmp, "runs-after"))
        finally:
            for tree in trees.values():
                if tree != REPO:
                    subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force",
                                    str(tree)], capture_output=True)
        names = [*RUNS, "td3-erm-resumed", "td3-erm-hopper-across"]
        same = 0
        for name in names:
            b = Path(tmp, "runs-before", name.replace("-across", ""))
            f = Path(tmp, "runs-after", name)
            ok = all(without_speed(b / n) == without_speed(f / n) for n in ("eval.csv", "train.csv")
                     if (b / n).exists() or (f / n).exists())
            same += ok
            print(f"{'same' if ok else 'DIFFERENT':>9}  {name}{'' if ok else differing(b, f)}")
    print(f"RESULT runs={len(names)} identical={same}")
    return 0 if same == len(names) else 1


if __name__ == "__main__":
    sys.exit(main())
