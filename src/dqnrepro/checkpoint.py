"""The checkpoint file format: one file per agent and one per population, written atomically and
durably, loadable with ``torch.load(weights_only=True)``.

A population trains with stacked tensors ``[K, ...]``; an agent's checkpoint holds agent k's slice of
every one of them (online and target weights, optimiser state, replay contents) plus its counters, RNG
states and MLflow run id, so each agent's MLflow run carries a complete, self-contained checkpoint. The
population checkpoint (``checkpoint.pt`` in the job's folder, ``checkpoint.json`` beside it) holds the
loop's whole state; what it must contain, by key, is ``POPULATION_KEYS``. When a checkpoint is written
is the loop's business (``checkpointer.py``); whether a job may resume from one, the setup's
(``resume.py``).
"""

from __future__ import annotations

import errno
import json
import shutil
import zipfile
from pathlib import Path
from typing import Any

import torch

from dqnrepro.config import ConfigError
from dqnrepro.files import atomic_write, atomic_write_text, check_user_file

FORMAT_VERSION = 1
POPULATION_CHECKPOINT = "checkpoint.pt"  # in a job's output folder; per-agent ones live in seed<N>/


class CheckpointError(ConfigError):
    """A checkpoint that cannot be resumed from; the message names the file and what to do."""


def save_checkpoint(path: Path, payload: dict[str, Any]) -> Path:
    """A checkpoint, written atomically and durably; a full disk says so."""
    try:
        return atomic_write(
            path, lambda tmp: torch.save({"format_version": FORMAT_VERSION, **payload}, tmp), durable=True
        )
    except (OSError, RuntimeError) as err:
        free = shutil.disk_usage(path.parent).free if path.parent.is_dir() else -1
        if isinstance(err, OSError) and err.errno != errno.ENOSPC and "No space" not in str(err):
            raise
        if isinstance(err, RuntimeError) and free > 1 << 26:  # not a full disk: torch's own error
            raise
        raise OSError(
            errno.ENOSPC,
            f"no space left to write {path} ({free / 2**20:.0f} MiB free): free space or choose another "
            "output_dir; the previous checkpoint, if any, is intact",
        ) from None


def load_checkpoint(path: Path, max_bytes: int | None = None) -> dict[str, Any]:
    """A checkpoint's payload, its entries sized first (``check_entries``)."""
    check_entries(path, max_bytes)
    return torch.load(path, map_location="cpu", weights_only=True)


def check_entries(path: Path, max_bytes: int | None = None) -> int:
    """What loading ``path`` will hold, read from its zip directory before anything is inflated: refused
    if an entry is compressed (``torch.save`` stores every entry as it is, so a file's entries never
    hold more than its own size; a crafted 2 MB file could inflate to gigabytes) or if they come to more
    than ``max_bytes``. Returns their size. A FIFO or a device is refused before it is opened."""
    try:
        check_user_file(path, "checkpoint")
    except ConfigError as err:
        raise CheckpointError(f"resume: {err}") from None
    try:
        with zipfile.ZipFile(path) as archive:
            entries = archive.infolist()
    except (zipfile.BadZipFile, OSError) as err:
        raise CheckpointError(
            f"resume: checkpoint {str(path)!r} cannot be read ({type(err).__name__}: {str(err)[:200]}); "
            "it is corrupt or not a dqnrepro checkpoint (torch's zip format): resume from another one, "
            "or start afresh"
        ) from None
    packed = [e for e in entries if e.compress_type != zipfile.ZIP_STORED or e.file_size > e.compress_size]
    total = sum(e.file_size for e in entries)
    if packed:
        raise CheckpointError(
            f"resume: {str(path)!r} holds compressed entries ({packed[0].filename!r} and {len(packed) - 1} "
            f"more, {total / 2**30:.2f} GiB once inflated from a {path.stat().st_size / 2**20:.1f} MiB "
            "file): torch.save never compresses, so it was not written by dqnrepro; it is not loaded"
        )
    if max_bytes is not None and total > max_bytes:
        raise CheckpointError(
            f"resume: {str(path)!r} needs {total / 2**30:.1f} GiB to load and this machine has "
            f"{max_bytes / 2**30:.1f} GiB available: resume it on a machine with more memory"
        )
    return total


def read_population_checkpoint(path: Path, version: str, max_bytes: int | None = None) -> dict[str, Any]:
    """Load a population checkpoint, refusing a missing, unreadable, oversized or foreign file by name."""
    if not path.is_file():
        raise CheckpointError(
            f"resume: checkpoint {str(path)!r} does not exist; give a checkpoint.pt path, "
            "an MLflow run id, or resume=auto"
        )
    try:
        payload = load_checkpoint(path, max_bytes)
    except CheckpointError:
        raise
    except Exception as err:
        if "weights_only" in str(err) or "Weights only load failed" in str(err):
            raise CheckpointError(
                f"resume: checkpoint {str(path)!r} holds objects other than tensors and plain data, which "
                "torch.load(weights_only=True) refuses to build (such a file can run code when loaded "
                "otherwise): it is not a dqnrepro checkpoint; never load it with weights_only=False "
                "unless you trust where it came from"
            ) from None
        raise CheckpointError(
            f"resume: checkpoint {str(path)!r} cannot be read ({type(err).__name__}: {str(err)[:200]}); "
            "it is corrupt or not a dqnrepro checkpoint: resume from another one, or start afresh"
        ) from None
    if not isinstance(payload, dict) or payload.get("kind") != "population":
        raise CheckpointError(
            f"resume: {str(path)!r} is not a population checkpoint (per-agent checkpoints in seed<N>/ hold "
            f"one finished agent); resume from the job folder's {POPULATION_CHECKPOINT}"
        )
    if payload.get("format_version") != FORMAT_VERSION:  # the format decides, not the package version
        raise CheckpointError(
            f"resume: {str(path)!r} is in checkpoint format {payload.get('format_version')} (written by "
            f"dqnrepro {payload.get('dqnrepro_version')}); this dqnrepro {version} reads format "
            f"{FORMAT_VERSION}: resume it with the version that wrote it, or start afresh"
        )
    return payload


# What a population checkpoint must hold, by key: the type of its value, and for per-agent values
# their length (K: one per agent; "rows": one per live agent). The loop's state (LoopState) says the
# rest when it loads: anything it cannot take is refused as a CheckpointError before any run reopens.
POPULATION_KEYS: dict[str, tuple[type | tuple[type, ...], str | None]] = {
    "config": (dict, None),
    "study": (str, None),
    "run_ids": (list, "K"),
    "finished": (bool, None),
    "env_step": (int, None),
    "elapsed_s": ((int, float), None),
    "active": (torch.Tensor, "K"),
    "live": (torch.Tensor, None),
    "episodes_done": (torch.Tensor, "K"),
    "episode_return": (torch.Tensor, "K x num_envs"),  # per env
    "episode_length": (torch.Tensor, "K x num_envs"),
    "history": (list, "K"),
    "loss_sum": (torch.Tensor, "rows"),
    "q_sum": (torch.Tensor, "rows"),
    "window_updates": (int, None),
    "window_step": (int, None),
    "results": (dict, None),
    "failures": (dict, None),
    "failed_agents": (list, None),
    "obs": (torch.Tensor, "K x num_envs"),
    "learner": (dict, None),
    "replay": (dict, None),
    "exploration_rngs": (list, "K"),
    "envs": (list, "K x num_envs"),
    "evaluator": (dict, None),
    "rng": (dict, None),
}


def check_population_payload(
    payload: dict[str, Any], path: Path, num_agents: int, envs_per_agent: int = 1
) -> None:
    """Refuse a population checkpoint whose structure cannot be this job's: a key missing or of the
    wrong type, per-agent values not one per agent, live rows that are not agents of the job."""

    def refuse(what: str) -> None:
        raise CheckpointError(
            f"resume: {str(path)!r} is not a complete population checkpoint of this job: {what}; "
            "resume from another checkpoint, or start afresh"
        )

    for key, (kind, _) in POPULATION_KEYS.items():
        if key not in payload:
            refuse(f"it has no {key!r}")
        if not isinstance(payload[key], kind) or (kind is int and isinstance(payload[key], bool)):
            refuse(f"{key!r} is a {type(payload[key]).__name__}")
    live = payload["live"]
    if live.dim() != 1 or live.numel() == 0 or live.dtype != torch.int64:
        refuse(f"'live' has shape {tuple(live.shape)} and dtype {live.dtype}")
    agents = live.tolist()
    if len(set(agents)) != len(agents) or not all(0 <= k < num_agents for k in agents):
        refuse(f"'live' ({agents}) are not distinct agents of this job's {num_agents}")
    sizes = {"K": num_agents, "rows": len(agents), "K x num_envs": num_agents * envs_per_agent}
    for key, (_, length) in POPULATION_KEYS.items():
        if length is None:
            continue
        value = payload[key]
        entries = (value.shape[0] if value.dim() else -1) if isinstance(value, torch.Tensor) else len(value)
        if entries != sizes[length]:
            refuse(f"{key!r} holds {entries} entries, not {sizes[length]} ({length})")
    for key in ("online", "target"):
        flat = payload["learner"].get(key)
        if not isinstance(flat, torch.Tensor) or flat.dim() != 2 or flat.shape[0] != len(agents):
            refuse(f"learner.{key} is not one row of weights per live agent")


def write_population_metadata(path: Path, metadata: dict[str, Any]) -> None:
    """The config and progress of a population checkpoint, beside it as JSON: ``resume=auto`` matches
    configs without loading checkpoints (an Atari one holds gigabytes of replay)."""
    atomic_write_text(path.with_suffix(".json"), json.dumps(metadata, default=str))


def read_population_metadata(checkpoint: Path) -> dict:
    """``checkpoint.json`` beside a population checkpoint ({} if there is none)."""
    meta = checkpoint.with_suffix(".json")
    if not meta.is_file():
        return {}
    try:
        found = json.loads(meta.read_text())
    except (OSError, ValueError) as err:
        raise CheckpointError(
            f"resume: {str(meta)!r} is not readable JSON ({err}): it is damaged; delete it (the checkpoint "
            "beside it is read without it) or resume from another checkpoint"
        ) from None
    if not isinstance(found, dict):
        raise CheckpointError(
            f"resume: {str(meta)!r} holds a {type(found).__name__}, not checkpoint metadata"
        )
    return found
