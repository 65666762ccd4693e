"""Checkpoints: one file per agent, written atomically, loadable with ``torch.load(weights_only=True)``.

A population trains with stacked tensors ``[K, ...]``; a checkpoint holds agent k's slice of every
one of them (online and target weights, optimiser state, replay contents) plus its counters, RNG
states and MLflow run id, so each agent's MLflow run carries a complete, self-contained checkpoint.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import torch

FORMAT_VERSION = 1


def agent_slice(value: Any, agent: int, num_agents: int) -> Any:
    """Agent ``agent``'s part of a (nested) state: tensors with a leading K axis are cut to ``[1, ...]``."""
    if isinstance(value, torch.Tensor):
        if value.dim() >= 1 and value.shape[0] == num_agents:
            return value[agent : agent + 1].detach().cpu().clone()
        return value.detach().cpu().clone()
    if isinstance(value, dict):
        return {k: agent_slice(v, agent, num_agents) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(agent_slice(v, agent, num_agents) for v in value)
    return value


def save_checkpoint(path: Path, payload: dict[str, Any]) -> Path:
    """Write to a temporary file in the same folder, then rename: a kill mid-write keeps the old file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        torch.save({"format_version": FORMAT_VERSION, **payload}, tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def load_checkpoint(path: Path) -> dict[str, Any]:
    return torch.load(path, map_location="cpu", weights_only=True)
