"""Power of the Table 1 plan's pooled test (docs/replication.md, "Table 1 at 1M"), simulated with
the report's own test (ermrl.reports.pooled.pooled_p, its default 20,000 draws) on designs of
twelve cells, five seeds a side, normal returns:

- null: no effect in any cell (the rate of a verdict, which should be near alpha);
- paper: each cell's two arms drawn with the paper's Table 1 means and stds (v2 tasks);
- half: the paper's stds, each cell's difference of means halved;
- d=0.5: a standardised effect of 0.5 (within-arm sd) in every cell.

For each: the primary test's power at alpha 0.05, the share of designs where the family by
algorithm (Holm over 3) and by task (Holm over 4) names any verdict, and the secondary test
without TD3 on HalfCheetah (eleven cells).
    python benchmarks/pooled_power.py [--designs 2000] [--seed 0]
"""

from __future__ import annotations

import argparse
from importlib import resources
from io import StringIO

import numpy as np
import pandas as pd

from ermrl.reports import pooled
from ermrl.reports.significance import holm

ALGOS, TASKS, N = ("DDPG", "TD3", "SAC"), ("HalfCheetah", "Hopper", "Walker2d", "Swimmer"), 5


def paper() -> dict[tuple[str, str], tuple[float, float, float, float]]:
    """(algo, task) -> (base mean, base sd, erm mean, erm sd), the paper's Table 1."""
    text = resources.files("ermrl.data").joinpath("paper_table1.csv").read_text()
    t = pd.read_csv(StringIO(text), comment="#")
    get = {(r.row, r.env.split("-")[0]): (r.mean, r.std) for r in t.itertuples()}
    return {(a, e): (*get[(a, e)], *get[(f"{a}+ERM", e)]) for a in ALGOS for e in TASKS}


def scenario(name: str, rng: np.random.Generator) -> list[pooled.Cell]:
    cells = []
    for mb, sb, me, se in paper().values():
        if name == "null":
            me, se = mb, sb
        elif name == "half":
            me = mb + (me - mb) / 2
        elif name == "d=0.5":
            me, se = mb + 0.5 * sb, sb
        cells.append((rng.normal(me, se, N), rng.normal(mb, sb, N)))
    return cells


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--designs", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    keys = list(paper())
    td3_hc = keys.index(("TD3", "HalfCheetah"))
    by_algo = [[i for i, k in enumerate(keys) if k[0] == a] for a in ALGOS]
    by_task = [[i for i, k in enumerate(keys) if k[1] == e] for e in TASKS]
    d = {k: (me - mb) / np.sqrt((sb**2 + se**2) / 2) for k, (mb, sb, me, se) in paper().items()}
    print("the paper's standardised effects (difference / rms of the two stds): "
          + ", ".join(f"{a} {e} {v:+.2f}" for (a, e), v in d.items())
          + f"; mean {np.mean(list(d.values())):+.2f}")
    for name in ("null", "paper", "half", "d=0.5"):
        rng = np.random.default_rng(args.seed)
        hits = np.zeros(4)
        for _ in range(args.designs):
            cells = scenario(name, rng)
            p = pooled.pooled_p(cells)[0]
            pa = holm(np.array([pooled.pooled_p([cells[i] for i in g])[0] for g in by_algo]))
            pt = holm(np.array([pooled.pooled_p([cells[i] for i in g])[0] for g in by_task]))
            p11 = pooled.pooled_p([c for i, c in enumerate(cells) if i != td3_hc])[0]
            hits += [p < 0.05, (pa < 0.05).any(), (pt < 0.05).any(), p11 < 0.05]
        r = hits / args.designs
        print(f"RESULT scenario={name} designs={args.designs} primary={r[0]:.3f} "
              f"by_algo_any={r[1]:.3f} by_task_any={r[2]:.3f} without_td3_hc={r[3]:.3f}")


if __name__ == "__main__":
    main()
