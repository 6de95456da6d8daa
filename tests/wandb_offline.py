"""Read back what W&B wrote offline (`WANDB_MODE=offline`): every `run-<id>.wandb` under a W&B
dir, by run id (the reader is ermrl's, training/wandb_log.py)."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

from ermrl.training.wandb_log import history, records


def runs(wandb_dir: Path) -> dict[str, dict[str, Any]]:
    """run id -> its run record's fields and every history row (all its offline sessions)."""
    found: dict[str, dict[str, Any]] = defaultdict(lambda: {"history": [], "sessions": 0})
    for path in sorted(Path(wandb_dir).rglob("run-*.wandb")):
        run_id = path.stem.removeprefix("run-")
        for kind, rec in records(path):
            if kind == "run":
                found[run_id].update(
                    name=rec.run.display_name, group=rec.run.run_group, job_type=rec.run.job_type,
                    project=rec.run.project,
                    config={i.key: json.loads(i.value_json) for i in rec.run.config.update})
                found[run_id]["sessions"] += 1
        found[run_id]["history"] += history(path)
    return dict(found)
