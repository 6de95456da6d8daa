"""Reading back what W&B wrote offline: a `run-<id>.wandb` transaction log, as its history rows.

The W&B tracker reads the logs of a killed session (wandb_tracker.py) to know which rows W&B
wrote before the kill; the tests read every session's. W&B's own Python reader of these files
is gone (its Go core writes them), so this reads the format: a 7-byte header (':W&B', magic,
version), then LevelDB-log records (crc32, length, type: full, first, middle, last) in 32 KiB
blocks, each a `wandb_internal_pb2.Record`. A file that does not read as one is an error
(ValueError), never a guess.
"""

from __future__ import annotations

import importlib
import json
import struct
from pathlib import Path
from typing import Any

from ermrl.core import reading

BLOCK, HEADER = 32768, 7
FULL, FIRST, MIDDLE, LAST = 1, 2, 3, 4
LIMIT = 1 << 30  # an offline log of a 1M-step run at the default rows is a few MiB


def payloads(path: Path) -> list[bytes]:
    size = reading.regular_size(path)
    if size is None or size > LIMIT:
        raise ValueError(f"'{path}' is not a plain file of at most {LIMIT >> 20} MiB")
    with open(path, "rb") as f:
        data = f.read(LIMIT)
    if data[:4] != b":W&B":
        raise ValueError(f"'{path}' is not a W&B transaction log")
    pos, out, part = HEADER, [], b""
    while pos + HEADER <= len(data):
        if BLOCK - pos % BLOCK < HEADER:  # the block's tail is padding
            pos += BLOCK - pos % BLOCK
            continue
        _, length, kind = struct.unpack("<IHB", data[pos:pos + HEADER])
        if kind == 0 or pos + HEADER + length > len(data):  # the end, or a kill's cut record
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


def records(path: Path) -> list[tuple[str, Any]]:
    """(record kind, record) of each complete record in the log."""
    # protobuf's generated module: its classes are made at import, unseen by a type checker
    pb: Any = importlib.import_module("wandb.proto.wandb_internal_pb2")
    out = []
    for raw in payloads(path):
        rec = pb.Record()
        rec.ParseFromString(raw)
        out.append((rec.WhichOneof("record_type") or "", rec))
    return out


def history(path: Path) -> list[dict[str, Any]]:
    """The log's history rows: {key: value} with W&B's `_step` among them."""
    return [{i.key or "/".join(i.nested_key): json.loads(i.value_json) for i in r.history.item}
            for kind, r in records(path) if kind == "history"]


def last_steps(paths: list[Path]) -> dict[str, int]:
    """The last step of each section ('train', 'eval': a key's prefix) these logs hold."""
    last: dict[str, int] = {}
    for path in paths:
        for row in history(path):
            for section in {k.split("/", 1)[0] for k in row if "/" in k}:
                last[section] = max(last.get(section, -1), int(row["_step"]))
    return last
