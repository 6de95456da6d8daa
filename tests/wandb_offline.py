"""Read back what W&B wrote offline (`WANDB_MODE=offline`): each `run-<id>.wandb` transaction
log under a W&B dir, as (run id, records). W&B's Python reader of these files is gone (its Go
core writes them), so this reads the format itself: a 7-byte header (':W&B', magic, version),
then LevelDB-log records (crc32, length, type: full, first, middle, last) in 32 KiB blocks,
each a `wandb_internal_pb2.Record`."""

from __future__ import annotations

import json
import struct
from collections import defaultdict
from pathlib import Path
from typing import Any

BLOCK, HEADER = 32768, 7
FULL, FIRST, MIDDLE, LAST = 1, 2, 3, 4


def payloads(path: Path) -> list[bytes]:
    data, pos, out, part = path.read_bytes(), HEADER, [], b""
    assert data[:4] == b":W&B", f"{path} is not a W&B transaction log"
    while pos + HEADER <= len(data):
        if BLOCK - pos % BLOCK < HEADER:  # the block's tail is padding
            pos += BLOCK - pos % BLOCK
            continue
        _, length, kind = struct.unpack("<IHB", data[pos:pos + HEADER])
        if kind == 0:
            break
        chunk, pos = data[pos + HEADER:pos + HEADER + length], pos + HEADER + length
        if kind == FULL:
            out.append(chunk)
        elif kind == FIRST:
            part = chunk
        elif kind == MIDDLE:
            part += chunk
        elif kind == LAST:
            out.append(part + chunk)
    return out


def runs(wandb_dir: Path) -> dict[str, dict[str, Any]]:
    """run id -> its run record's fields and every history row (all its offline sessions)."""
    from wandb.proto import wandb_internal_pb2 as pb

    found: dict[str, dict[str, Any]] = defaultdict(lambda: {"history": [], "sessions": 0})
    for path in sorted(Path(wandb_dir).rglob("run-*.wandb")):
        for raw in payloads(path):
            rec = pb.Record()
            rec.ParseFromString(raw)
            kind = rec.WhichOneof("record_type")
            if kind == "run":
                r = found[rec.run.run_id]
                r.update(name=rec.run.display_name, group=rec.run.run_group,
                         job_type=rec.run.job_type, project=rec.run.project,
                         config={i.key: json.loads(i.value_json) for i in rec.run.config.update})
                r["sessions"] += 1
            elif kind == "history":
                row = {i.key or "/".join(i.nested_key): json.loads(i.value_json)
                       for i in rec.history.item}
                found[path.stem.removeprefix("run-")]["history"].append(row)
    return dict(found)
