"""Resuming a job: which checkpoint (a path, an MLflow run id, or ``resume=auto``'s search), and whether
it fits this config (its structure, its finished flag, every key that changes what is learned).

Nothing here writes a file or touches a run: a checkpoint that does not fit is refused before the job's
runs reopen. The loop puts the accepted checkpoint's state back (``state.LoopState.load_state_dict``).
"""

from __future__ import annotations

import itertools
import json
import os
import sys
from pathlib import Path
from typing import Any

import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from dqnrepro import __version__
from dqnrepro.checkpoint import (
    POPULATION_CHECKPOINT,
    CheckpointError,
    check_population_payload,
    read_population_checkpoint,
    read_population_metadata,
)
from dqnrepro.config.choices import default_config
from dqnrepro.config.variant import BOOKKEEPING_KEYS, is_under
from dqnrepro.errors import ConfigError
from dqnrepro.files import JOB_IN_FOLDER, JobLock
from dqnrepro.hydra_folder import run_folder_template
from dqnrepro.memory import available_bytes

# What a resumed run may change.
RESUME_MAY_DIFFER = (*BOOKKEEPING_KEYS, "hydra")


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
# optimisers, which dqnrepro.fast.optimizers reproduces bit for bit (moved there from dqnrepro.optimizers).
MOVED_TARGETS = {
    "dqnrepro.agent.constant_lr": "dqnrepro.learners.constant_lr",
    "torch.optim.Adam": "dqnrepro.fast.optimizers.Adam",
    "torch.optim.AdamW": "dqnrepro.fast.optimizers.AdamW",
    "torch.optim.RMSprop": "dqnrepro.fast.optimizers.RMSprop",
    "dqnrepro.optimizers.Adam": "dqnrepro.fast.optimizers.Adam",
    "dqnrepro.optimizers.AdamW": "dqnrepro.fast.optimizers.AdamW",
    "dqnrepro.optimizers.RMSprop": "dqnrepro.fast.optimizers.RMSprop",
}
ABSENT = "<absent>"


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


AUTO_SEARCH_DEPTH = 6  # folders below a search root: a sweep's job folder is 2-3 below it
AUTO_SEARCH_FOLDERS = 20_000  # visited at most: a root such as / or $HOME is refused, not walked for hours


AUTO_ADVICE = (
    "give resume=<checkpoint.pt> or output_dir=<the job's folder>, or a hydra.run.dir whose fixed part is a "
    "folder of runs"
)


def check_search_root(root: Path) -> None:
    """A root resume=auto may search: never the filesystem's root or the home folder itself."""
    real = root.resolve()
    if len(real.parts) <= 1 or real == Path.home().resolve():
        raise ConfigError(
            f"resume=auto would search all of {str(real)!r} (the run folder's fixed part); {AUTO_ADVICE}"
        )


def check_auto_roots(config: DictConfig) -> None:
    """Before Hydra makes a run folder: resume=auto's search roots, from the launch's config (its hydra
    node's run and sweep folders), each one it may search (``check_search_root``)."""
    if config.get("resume") != "auto" or config.get("output_dir"):
        return
    raw = OmegaConf.to_container(config, resolve=False)
    assert isinstance(raw, dict)
    hydra_node = raw.get("hydra") or {}
    for section in ("run", "sweep"):
        template = (hydra_node.get(section) or {}).get("dir")
        fixed = _fixed_prefix(str(template), {**raw, "hydra": hydra_node}) if template else None
        if fixed is not None:
            check_search_root(fixed)


def _checkpoints_under(root: Path) -> list[Path]:
    """The population checkpoints (with their .json) at most ``AUTO_SEARCH_DEPTH`` folders below
    ``root``, links not followed; refused once ``AUTO_SEARCH_FOLDERS`` folders have been looked at."""
    check_search_root(root)
    found = []
    for visited, (folder, subfolders, files) in enumerate(os.walk(root), start=1):
        if visited > AUTO_SEARCH_FOLDERS:
            raise ConfigError(
                f"resume=auto: {str(root)!r} (the run folder's fixed part) holds more than "
                f"{AUTO_SEARCH_FOLDERS:,} folders to search; {AUTO_ADVICE}"
            )
        if len(Path(folder).relative_to(root).parts) >= AUTO_SEARCH_DEPTH:
            subfolders.clear()
        checkpoint = Path(folder) / POPULATION_CHECKPOINT
        if POPULATION_CHECKPOINT in files and checkpoint.with_suffix(".json").is_file():
            found.append(checkpoint)
    return found


def auto_checkpoint_candidates(
    search_roots: list[Path], current: dict, ignored: tuple[str, ...], defaults: dict | None = None
) -> list[Path]:
    """The unfinished population checkpoints under ``search_roots`` whose ``checkpoint.json`` says they
    were written with ``current``'s config, newest first. A .json that cannot be read or holds no config
    is passed over (it is not this job's), never an error that would block every resume=auto."""
    candidates = [p for root in search_roots if root.is_dir() for p in _checkpoints_under(root)]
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


def load_resume(
    resume: str | None,
    resolved: dict,
    tracking_uri: str | None,
    name: str,
    num_agents: int,
    output_dir: str | None = None,
) -> dict | None:
    """The population checkpoint ``resume`` names (a path, an MLflow run id or ``auto``), checked against
    this config; None to start afresh."""
    if not resume:
        return None
    defaults = default_config()
    if resume != "auto":
        if Path(resume).suffix == ".pt" or "/" in resume or Path(resume).exists():
            path = Path(resume).expanduser().resolve()
            if path.exists() and not path.is_file():  # a folder, a FIFO, a link to /dev/zero
                kind = "a folder" if path.is_dir() else "not a regular file"
                raise ConfigError(
                    f"resume ({resume!r}) is {kind}: give the job's checkpoint.pt"
                    + (f" (e.g. resume={Path(resume) / POPULATION_CHECKPOINT})" if path.is_dir() else "")
                )
        else:
            path = _checkpoint_of_run(resume, tracking_uri)
        return _checked_resume(path, resolved, num_agents, defaults)
    roots = auto_resume_roots(name, output_dir, resolved)
    for path in auto_checkpoint_candidates(roots, resolved, RESUME_MAY_DIFFER, defaults):
        if JobLock.for_folder(
            path.parent
        ).held_elsewhere():  # its job is still running: not this one's to take
            print(f"dqnrepro: resume=auto passes over {path}: {JOB_IN_FOLDER}", file=sys.stderr)
            continue
        try:
            return _checked_resume(path, resolved, num_agents, defaults)
        except CheckpointError as err:  # someone else's or a damaged file: it must not block every resume
            print(f"dqnrepro: resume=auto passes over {path}: {err}", file=sys.stderr)
    print(
        "dqnrepro: resume=auto found no unfinished checkpoint of this config under "
        f"{' or '.join(map(str, roots))}; starting afresh",
        file=sys.stderr,
    )
    return None


def _checked_resume(path: Path, resolved: dict, num_agents: int, defaults: dict) -> dict:
    """A population checkpoint's payload, once its structure, its finished flag and its config check."""
    payload = read_population_checkpoint(path, __version__, available_bytes(torch.device("cpu")))
    envs_per_agent = int((resolved.get("env") or {}).get("num_envs", 1))
    check_population_payload(payload, path, num_agents, envs_per_agent)
    if payload.get("finished") or read_population_metadata(path).get("finished"):
        raise CheckpointError(f"resume: the job of {str(path)!r} already finished; nothing to resume")
    differences = config_differences(payload["config"], resolved, RESUME_MAY_DIFFER, defaults)
    if differences:
        raise CheckpointError(
            f"resume: {str(path)!r} was written with a different config: "
            + "; ".join(differences[:20])
            + ". Resume with the checkpoint's settings (its config.yaml), or start afresh without resume"
        )
    payload["path"] = path
    return payload


def auto_resume_roots(name: str, output_dir: str | None, resolved: dict | None = None) -> list[Path]:
    """Where resume=auto looks: the given output_dir; else outputs/<name>, multirun/<name> and the fixed
    part (up to the first ``${now:...}``) of this launch's hydra.run.dir and hydra.sweep.dir."""
    if output_dir:
        return [Path(output_dir).resolve()]
    roots = [Path.cwd() / "outputs" / name, Path.cwd() / "multirun" / name]
    if HydraConfig.initialized():
        hydra_node = OmegaConf.to_container(HydraConfig.get(), resolve=False)
        assert isinstance(hydra_node, dict)
        run_dir = run_folder_template() or hydra_node["run"]["dir"]  # as written (hydra_folder defers it)
        for template in (run_dir, hydra_node["sweep"]["dir"]):
            fixed = _fixed_prefix(str(template), {**(resolved or {}), "hydra": hydra_node})
            if fixed is not None:
                roots.append(fixed)
    return list(dict.fromkeys(root.resolve() for root in roots))


def _fixed_prefix(template: str, context: dict) -> Path | None:
    """``runs/${experiment_name}/${now:%H-%M}`` -> ``runs/cartpole``: the folders every launch shares."""
    fixed = list(itertools.takewhile(lambda part: "${now:" not in part, Path(template).parts))
    if not fixed:
        return None
    probe = OmegaConf.create({**context, "_dqnrepro_root": str(Path(*fixed))})
    try:
        return Path(str(probe._dqnrepro_root))
    except Exception:  # an interpolation only Hydra's job context resolves: not a place to search
        return None


def _checkpoint_of_run(run_id: str, tracking_uri: str | None) -> Path:
    """An MLflow run id: its job's checkpoint is in the run's tags."""
    if tracking_uri is None:
        raise ConfigError(f"resume ({run_id!r}) looks like a run id, but logging.mlflow=false; give a path")
    from mlflow.tracking import MlflowClient

    try:
        tags = MlflowClient(tracking_uri).get_run(run_id).data.tags
    except Exception as err:
        raise ConfigError(
            f"resume ({run_id!r}) is neither a checkpoint file nor a run in {tracking_uri} "
            f"({str(err)[:120]}); give a checkpoint.pt path, a run id, or resume=auto"
        ) from None
    if "resume_checkpoint" not in tags:
        raise ConfigError(f"resume: run {run_id} has no resume_checkpoint tag; give the checkpoint's path")
    return Path(tags["resume_checkpoint"])
