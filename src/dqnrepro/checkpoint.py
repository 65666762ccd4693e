"""Checkpoints: one file per agent, written atomically, loadable with ``torch.load(weights_only=True)``.

A population trains with stacked tensors ``[K, ...]``; a checkpoint holds agent k's slice of every
one of them (online and target weights, optimiser state, replay contents) plus its counters, RNG
states and MLflow run id, so each agent's MLflow run carries a complete, self-contained checkpoint.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import torch

from dqnrepro.config import ConfigError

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


# --- resuming a population from its checkpoint (``resume=...``)
POPULATION_CHECKPOINT = "checkpoint.pt"  # in a job's output folder; per-agent ones live in seed<N>/


class CheckpointError(ConfigError):
    """A checkpoint that cannot be resumed from; the message names the file and what to do."""


def flat_config(config: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in config.items():
        if isinstance(value, dict) and value:
            out.update(flat_config(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def config_differences(saved: dict, current: dict, ignored: tuple[str, ...]) -> list[str]:
    """Keys whose values differ between two resolved configs (top-level sections in ``ignored`` skipped)."""
    a, b = flat_config(saved), flat_config(current)
    keys = sorted(k for k in set(a) | set(b) if k.split(".")[0] not in ignored)
    return [
        f"{k}: checkpoint {a.get(k, '<absent>')!r}, now {b.get(k, '<absent>')!r}"
        for k in keys
        if a.get(k) != b.get(k)
    ]


def read_population_checkpoint(path: Path, version: str) -> dict[str, Any]:
    """Load a population checkpoint, refusing a missing, unreadable or foreign file by name."""
    if not path.is_file():
        raise CheckpointError(
            f"resume: checkpoint {str(path)!r} does not exist; give a checkpoint.pt path, "
            "an MLflow run id, or resume=auto"
        )
    try:
        payload = load_checkpoint(path)
    except Exception as err:
        raise CheckpointError(
            f"resume: checkpoint {str(path)!r} cannot be read ({type(err).__name__}: {str(err)[:200]}); "
            "it is corrupt or not a dqnrepro checkpoint: resume from another one, or start afresh"
        ) from None
    if not isinstance(payload, dict) or payload.get("kind") != "population":
        raise CheckpointError(
            f"resume: {str(path)!r} is not a population checkpoint (per-agent checkpoints in seed<N>/ hold "
            f"one finished agent); resume from the job folder's {POPULATION_CHECKPOINT}"
        )
    if payload.get("format_version") != FORMAT_VERSION or payload.get("dqnrepro_version") != version:
        raise CheckpointError(
            f"resume: {str(path)!r} was written by dqnrepro {payload.get('dqnrepro_version')} (checkpoint "
            f"format {payload.get('format_version')}); this is dqnrepro {version} (format {FORMAT_VERSION}): "
            "resume it with that version, or start afresh"
        )
    return payload


def write_population_metadata(path: Path, metadata: dict[str, Any]) -> None:
    """The config and progress of a population checkpoint, beside it as JSON: ``resume=auto`` matches
    configs without loading checkpoints (an Atari one holds gigabytes of replay)."""
    meta = path.with_suffix(".json")
    tmp = meta.with_name(f".{meta.name}.tmp")
    tmp.write_text(json.dumps(metadata, default=str))
    os.replace(tmp, meta)


def find_auto_checkpoint(search_roots: list[Path], current: dict, ignored: tuple[str, ...]) -> Path | None:
    """The newest unfinished population checkpoint under ``search_roots`` whose config matches ``current``."""
    candidates = []
    for root in search_roots:
        if root.is_dir():
            candidates += [p for p in root.rglob(POPULATION_CHECKPOINT) if p.with_suffix(".json").is_file()]
    for path in sorted(candidates, key=lambda p: p.stat().st_mtime, reverse=True):
        try:
            meta = json.loads(path.with_suffix(".json").read_text())
        except (OSError, ValueError):
            continue
        if not meta.get("finished") and not config_differences(meta["config"], current, ignored):
            return path
    return None
