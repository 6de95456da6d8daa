"""The trained policy as plain arrays (safetensors, no pickle) and a numpy-only forward pass.

A run's `policy.safetensors` holds the actor's Dense layers and, as metadata, what is needed to
act in the env's own units, so a policy can be deployed with numpy alone (no JAX).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ermrl.core.errors import RunDirError
from ermrl.core.folder import Folder

FILENAME = "policy.safetensors"


def _layers(actor_params: Any) -> list[tuple[np.ndarray, np.ndarray]]:
    net = actor_params["params"]["net"]
    return [(np.asarray(net[f"Dense_{i}"]["kernel"]), np.asarray(net[f"Dense_{i}"]["bias"]))
            for i in range(len(net))]


def save_policy(path: Path, actor_params: Any, *, algo: str, act_dim: int,
                action_low: list[float], action_high: list[float]) -> None:
    """Write atomically: a temporary file in the same folder, fsync, rename."""
    from safetensors.numpy import save

    tensors: dict[str, np.ndarray] = {}
    for i, (w, b) in enumerate(_layers(actor_params)):
        tensors[f"layer{i}.weight"] = np.ascontiguousarray(w, np.float32)
        tensors[f"layer{i}.bias"] = np.ascontiguousarray(b, np.float32)
    meta = {"format": "ermrl-policy-1", "algo": algo, "act_dim": str(act_dim),
            "action_low": json.dumps(action_low), "action_high": json.dumps(action_high)}
    Folder(path.parent).write(path.name, save(tensors, metadata=meta))


class NumpyPolicy:
    """obs -> action in the env's units; the deterministic policy (SAC: tanh of the mean)."""

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray]], act_dim: int,
                 low: np.ndarray, high: np.ndarray) -> None:
        self.layers, self.act_dim, self.low, self.high = layers, act_dim, low, high

    @classmethod
    def load(cls, run_dir: Path) -> NumpyPolicy:
        from safetensors import SafetensorError
        from safetensors.numpy import load_file

        path = Path(run_dir) / FILENAME
        if not path.is_file():
            raise RunDirError(f"no trained policy in '{run_dir}' (missing {FILENAME}); "
                              "is the run finished?")
        try:
            from safetensors import safe_open

            with safe_open(str(path), framework="numpy") as f:
                meta = f.metadata() or {}
            tensors = load_file(str(path))
            n = len(tensors) // 2
            layers = [(tensors[f"layer{i}.weight"], tensors[f"layer{i}.bias"]) for i in range(n)]
            low = np.asarray(json.loads(meta["action_low"]), np.float64)
            high = np.asarray(json.loads(meta["action_high"]), np.float64)
            act_dim = int(meta["act_dim"])
        except (SafetensorError, KeyError, ValueError, OSError) as e:
            raise RunDirError(f"'{path}' is not a readable ermrl policy ({e}); "
                              "re-run training or restore the file") from None
        return cls(layers, act_dim, low, high)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, np.float32)
        for i, (w, b) in enumerate(self.layers):
            x = x @ w + b
            if i < len(self.layers) - 1:
                x = np.maximum(x, 0.0)
        a = np.tanh(x[..., : self.act_dim]).astype(np.float64)  # SAC's head: mean comes first
        return (self.low + (a + 1.0) * 0.5 * (self.high - self.low)).astype(np.float32)
