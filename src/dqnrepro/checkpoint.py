"""Checkpoints: one file per agent, written atomically, loadable with ``torch.load(weights_only=True)``.

A population trains with stacked tensors ``[K, ...]``; a checkpoint holds agent k's slice of every
one of them (online and target weights, optimiser state, replay contents) plus its counters, RNG
states and MLflow run id, so each agent's MLflow run carries a complete, self-contained checkpoint.
"""

from __future__ import annotations

import errno
import json
import os
import secrets
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from dqnrepro import __version__
from dqnrepro.config import ConfigError

if TYPE_CHECKING:
    from dqnrepro.job import Job
    from dqnrepro.state import LoopState

FORMAT_VERSION = 1


def agent_slice(value: Any, agent: int, num_agents: int) -> Any:
    """Agent ``agent``'s part of a (nested) state: tensors with a leading K axis are cut to ``[1, ...]``."""
    if isinstance(value, torch.Tensor):
        whole = value.untyped_storage().nbytes() == value.numel() * value.element_size()
        if num_agents == 1 and whole:  # nothing to cut: no copy (a replay may be most of the memory)
            return value.detach().cpu()
        if value.dim() >= 1 and value.shape[0] == num_agents:
            return value[agent : agent + 1].detach().cpu().clone()
        return value.detach().cpu().clone()
    if isinstance(value, dict):
        return {k: agent_slice(v, agent, num_agents) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(agent_slice(v, agent, num_agents) for v in value)
    return value


def atomic_write(path: Path, write: Callable[[Path], Any], durable: bool = False) -> Path:
    """``write(tmp)`` into a fresh temporary file beside ``path``, then rename it over ``path``: a kill
    mid-write keeps the old file, and a symlink planted at ``path`` is replaced, never followed.
    ``durable``: fsync the file and its folder (checkpoints), so a crash of the machine keeps it too."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _new_temporary(path)
    try:
        write(Path(tmp))
        if durable:
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        os.replace(tmp, path)
        if durable:
            folder = os.open(path.parent, os.O_RDONLY)
            try:
                os.fsync(folder)
            finally:
                os.close(folder)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _new_temporary(path: Path) -> str:
    """A new empty file beside ``path`` (O_EXCL: never an existing file or link), with the permissions
    the user's umask gives (tempfile.mkstemp's are 0600, which would hide a job's files from its group)."""
    while True:
        tmp = str(path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp")
        try:
            os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
            return tmp
        except FileExistsError:
            continue


def atomic_write_text(path: Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text))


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


# Components moved since format 1: a checkpoint's config naming the old place means the new one.
# Targets that name the same component under another name: an older checkpoint's, or torch.optim's
# optimisers, which dqnrepro.optimizers reproduces bit for bit.
MOVED_TARGETS = {
    "dqnrepro.agent.constant_lr": "dqnrepro.learners.constant_lr",
    "torch.optim.Adam": "dqnrepro.optimizers.Adam",
    "torch.optim.AdamW": "dqnrepro.optimizers.AdamW",
    "torch.optim.RMSprop": "dqnrepro.optimizers.RMSprop",
}
ABSENT = "<absent>"


def is_under(key: str, sections: tuple[str, ...]) -> bool:
    """``key`` (dotted) is one of ``sections`` or inside one: "logging.progress" is under "logging"."""
    return any(key == s or key.startswith(f"{s}.") for s in sections)


def config_differences(
    saved: dict, current: dict, ignored: tuple[str, ...], defaults: dict | None = None
) -> list[str]:
    """Keys whose values differ between two resolved configs (keys under ``ignored`` skipped).

    A key the saved config lacks (added to the project after it was written) counts as its default
    from ``defaults``, so a new key left at its default never makes an older checkpoint incompatible.
    """
    a, b = flat_config(saved), flat_config(current)
    for flat in (a, b):
        for key, value in flat.items():
            if key.endswith("_target_") and value in MOVED_TARGETS:
                flat[key] = MOVED_TARGETS[value]
    fill = flat_config(defaults or {})
    keys = sorted(k for k in set(a) | set(b) if not is_under(k, ignored))
    differences = []
    for k in keys:
        was = a[k] if k in a else fill.get(k, ABSENT)
        if was != b.get(k, ABSENT):
            shown = repr(was) if k in a or was == ABSENT else f"<absent: default {was!r}>"
            differences.append(f"{k}: checkpoint {shown}, now {b.get(k, ABSENT)!r}")
    return differences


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
    "episode_return": (torch.Tensor, "K"),
    "episode_length": (torch.Tensor, "K"),
    "history": (list, "K"),
    "loss_sum": (torch.Tensor, "rows"),
    "q_sum": (torch.Tensor, "rows"),
    "window_updates": (int, None),
    "window_step": (int, None),
    "results": (dict, None),
    "failures": (dict, None),
    "failed_agents": (list, None),
    "obs": (torch.Tensor, "K"),
    "learner": (dict, None),
    "replay": (dict, None),
    "exploration_rngs": (list, "K"),
    "envs": (list, "K"),
    "evaluator": (dict, None),
    "rng": (dict, None),
}


def check_population_payload(payload: dict[str, Any], path: Path, num_agents: int) -> None:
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
    sizes = {"K": num_agents, "rows": len(agents)}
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


def auto_checkpoint_candidates(
    search_roots: list[Path], current: dict, ignored: tuple[str, ...], defaults: dict | None = None
) -> list[Path]:
    """The unfinished population checkpoints under ``search_roots`` whose ``checkpoint.json`` says they
    were written with ``current``'s config, newest first. A .json that cannot be read or holds no config
    is passed over (it is not this job's), never an error that would block every resume=auto."""
    candidates = []
    for root in search_roots:
        if root.is_dir():
            candidates += [p for p in root.rglob(POPULATION_CHECKPOINT) if p.with_suffix(".json").is_file()]
    matching = []
    for path in sorted(set(candidates), key=lambda p: p.stat().st_mtime, reverse=True):
        try:
            meta = json.loads(path.with_suffix(".json").read_text())
        except (OSError, ValueError):
            continue
        if not isinstance(meta, dict) or not isinstance(meta.get("config"), dict) or meta.get("finished"):
            continue
        if not config_differences(meta["config"], current, ignored, defaults):
            matching.append(path)
    return matching


class PopulationCheckpointer:
    """The job's population checkpoint, ``<output_dir>/checkpoint.pt`` with ``checkpoint.json`` beside
    it: when one is due, writing it (the job's identity plus ``LoopState.state_dict()``), and keeping an
    agent's last good one when it diverges."""

    def __init__(self, job: Job, every_env_steps: int | None) -> None:
        self.job = job
        self.path = job.checkpoint_path
        self.every = every_env_steps
        self.write_stats: dict[str, float] = {}  # the last checkpoint's size and write time

    def due(self, env_step: int) -> bool:
        return self.every is not None and env_step % self.every == 0

    def save(self, state: LoopState) -> Path:
        """Everything needed to continue exactly, written atomically; metrics flushed first, so the
        store holds every point up to this step."""
        job = self.job
        job.tracker.flush()
        payload = {
            "kind": "population",
            "dqnrepro_version": __version__,
            "config": job.resolved,
            "study": job.study,
            "run_ids": self.run_ids(),
            "finished": False,
            **state.state_dict(),
        }
        began = time.perf_counter()
        save_checkpoint(self.path, payload)
        self.write_stats = {
            "bytes": self.path.stat().st_size,
            "write_s": round(time.perf_counter() - began, 3),
        }
        self.write_metadata(False, state.env_step)
        return self.path

    def run_ids(self) -> list[str]:
        return [self.job.tracker.runs.get(s, "") for s in self.job.seeds]  # "": a queued seed, no run yet

    def write_metadata(self, finished: bool, env_step: int) -> None:
        write_population_metadata(
            self.path,
            {
                "config": self.job.resolved,
                "finished": finished,
                "env_step": env_step,
                "run_ids": self.run_ids(),
                **self.write_stats,
            },
        )

    def keep_last_good(self, seed: int) -> Path | None:
        """The newest population checkpoint, written while every agent's weights were still finite,
        kept as ``seed<N>/last_good_checkpoint.pt`` (None if none was written yet)."""
        if not self.path.is_file():
            return None
        last_good = self.job.agent_dir(seed) / "last_good_checkpoint.pt"
        last_good.unlink(missing_ok=True)
        try:
            os.link(self.path, last_good)  # the next checkpoint replaces the name, not this file
        except OSError:
            shutil.copyfile(self.path, last_good)
        return last_good
