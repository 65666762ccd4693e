"""Validation right after composition: a bad value stops the program before anything is built or logged.

Interface:
- ``validate(cfg)``: the composed config checked; its plain sections returned as typed settings
  (``schema.TopLevel``).
- ``check_name(key, value, what)``: a study, experiment or option name that would be a path is refused.
- ``check_device(device)``: the torch device a ``device`` value names, refused where this machine has none.

The replay group's store declares how a step's data is learned from (``collection.collector_of``); its
collector checks the keys it reads and refuses those it does not use (``collectors``).

Two layers: the plain sections (``budget``, ``agent``, ``eval``, ``logging`` and the top-level keys) are
checked against their typed dataclasses (``schema``: unknown keys and wrong types) and then against
their allowed ranges; component groups (``network``, ``replay``, ``learner``, ...) are checked against
their constructor's parameters (``components.check_component_keys``), and their own constructors check
ranges when they are built (``components.build``). Every message names the key, the value and what is
allowed.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException

from dqnrepro.collection import collector_of
from dqnrepro.config.components import COMPONENT_GROUPS, check_component_keys, check_targets
from dqnrepro.config.schema import (
    MLFLOW_PROCESS,
    OBJECTIVES,
    PRECISIONS,
    EvalSettings,
    LoggingSettings,
    TopLevel,
)
from dqnrepro.errors import ConfigError


def check_name(key: str, value: str, what: str = "a name") -> None:
    """Study, experiment and option names become folder and file names: refuse what would be a path."""
    bad = (
        not value
        or value in (".", "..")
        or len(value.encode()) > 200  # bytes: a folder name's limit is 255 of them
        or any(c in value for c in "/\\")
        or any(ord(c) < 32 for c in value)
    )
    if bad:
        raise ConfigError(
            f"{key} ({value[:80]!r}{'...' if len(value) > 80 else ''}) must be {what}: a name of 1-200 bytes "
            "without '/', '\\' or control "
            "characters, and not '.' or '..'"
        )


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _require(ok: bool, key: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{key} ({value!r}) {allowed}")


def _check_types(cfg: DictConfig) -> TopLevel:
    container = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(container, dict)
    plain = {k: v for k, v in container.items() if k not in COMPONENT_GROUPS}
    plain.pop("hydra", None)
    try:
        typed = OmegaConf.merge(_open_schema(), plain)
    except OmegaConfBaseException as err:
        key = str(getattr(err, "full_key", "") or "")
        first_line = str(getattr(err, "msg", err)).splitlines()[0]
        if isinstance(err, ConfigKeyError):
            section, _, _ = key.rpartition(".")
            schema: Any = TopLevel
            for part in filter(None, section.split(".")):
                schema = {f.name: f.default_factory for f in fields(schema)}[part]
            allowed = [f.name for f in fields(schema)] + ([] if section else list(COMPONENT_GROUPS))
            raise ConfigError(
                f"{key} is not a known key; allowed in {section or 'the top level'}: {allowed}"
            ) from None
        raise ConfigError(f"{key}: {first_line}") from None
    return OmegaConf.to_object(typed)  # type: ignore[return-value]


def _open_schema() -> DictConfig:
    """``TopLevel`` as a config that takes the composed values: OmegaConf makes a frozen dataclass's node
    (and each section's) read-only, and the typed settings it returns are frozen all the same."""
    schema = OmegaConf.structured(TopLevel)
    sections = [schema[f.name] for f in fields(TopLevel) if isinstance(schema[f.name], DictConfig)]
    for node in (schema, *sections):
        OmegaConf.set_readonly(node, False)
    return schema


def check_device(device: str) -> torch.device:
    try:
        dev = torch.device(device)
    except RuntimeError:
        raise ConfigError(f"device ({device!r}) is not a torch device; use cpu, cuda or cuda:N") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(
            f"device ({device!r}) asks for CUDA, but torch.cuda.is_available() is False; use device=cpu"
        )
    if dev.type not in ("cpu", "cuda"):
        raise ConfigError(f"device ({device!r}) is not supported; use cpu, cuda or cuda:N")
    return dev


def _check_logging(lg: LoggingSettings) -> None:
    """The logging section: intervals, waits and where MLflow runs."""
    _require(
        lg.train_every_env_steps >= 1,
        "logging.train_every_env_steps",
        lg.train_every_env_steps,
        "must be >= 1",
    )
    _require(
        lg.mlflow_process in MLFLOW_PROCESS,
        "logging.mlflow_process",
        lg.mlflow_process,
        f"must be one of {', '.join(MLFLOW_PROCESS)}",
    )
    _require(lg.flush_every_s >= 0, "logging.flush_every_s", lg.flush_every_s, "must be >= 0")
    _require(lg.server_wait_s >= 0, "logging.server_wait_s", lg.server_wait_s, "must be >= 0 seconds")
    _require(
        lg.locked_store_wait_s >= 0,
        "logging.locked_store_wait_s",
        lg.locked_store_wait_s,
        "must be >= 0 seconds",
    )


def _check_eval(e: EvalSettings) -> None:
    """The eval section: episodes, epsilon, periodic evaluation and the video settings."""
    _require(e.episodes >= 0, "eval.episodes", e.episodes, "must be >= 0")
    _require(0.0 <= e.epsilon <= 1.0, "eval.epsilon", e.epsilon, "must be in [0, 1]")
    _require(
        e.every_env_steps is None or e.every_env_steps >= 1,
        "eval.every_env_steps",
        e.every_env_steps,
        "must be >= 1 or null",
    )
    _require(
        1 <= e.envs <= max(e.episodes, 1),
        "eval.envs",
        e.envs,
        f"must be >= 1 and at most eval.episodes ({e.episodes}): each env plays a share of the episodes",
    )
    _require(
        1 <= e.video_episodes <= max(e.episodes, 1),
        "eval.video_episodes",
        e.video_episodes,
        f"must be >= 1 and at most eval.episodes ({e.episodes}): only evaluation episodes are recorded",
    )
    _require(not e.video or e.episodes >= 1, "eval.video", e.video, "needs eval.episodes >= 1")
    _require(
        not e.keep_best or (e.every_env_steps is not None and e.episodes >= 1),
        "eval.keep_best",
        e.keep_best,
        "keeps the best periodic evaluation's policy: it needs eval.every_env_steps and eval.episodes >= 1",
    )
    _require(e.video_max_frames >= 1, "eval.video_max_frames", e.video_max_frames, "must be >= 1")
    _require(
        16 <= e.video_max_width <= 1920, "eval.video_max_width", e.video_max_width, "must be in [16, 1920]"
    )


def _check_budget(top: TopLevel) -> None:
    b = top.budget
    _require(
        b.env_steps is not None or b.episodes is not None,
        "budget",
        "env_steps=null, episodes=null",
        "needs at least one of budget.env_steps or budget.episodes",
    )
    _require(b.env_steps is None or b.env_steps >= 1, "budget.env_steps", b.env_steps, "must be >= 1 or null")
    _require(b.episodes is None or b.episodes >= 1, "budget.episodes", b.episodes, "must be >= 1 or null")
    if b.stop_when_solved and not (top.eval.every_env_steps and top.eval.episodes >= 1):
        raise ConfigError(
            "budget.stop_when_solved (true) needs a periodic evaluation to decide it: eval.every_env_steps "
            f"({top.eval.every_env_steps}) must be set (e.g. 5000) and eval.episodes ({top.eval.episodes}) "
            "must be >= 1"
        )
    _require(
        b.stop_score is None or math.isfinite(b.stop_score),
        "budget.stop_score",
        b.stop_score,
        "must be a finite return or null (the env's solved_score)",
    )
    _require(
        b.confirm_episodes == 0 or (b.stop_when_solved and b.confirm_episodes >= 1),
        "budget.confirm_episodes",
        b.confirm_episodes,
        "must be 0, or >= 1 with budget.stop_when_solved=true (it confirms a stop; nothing else reads it)",
    )


def validate(cfg: DictConfig) -> TopLevel:
    """Check the composed config; return the plain sections as typed settings."""
    missing = [g for g in COMPONENT_GROUPS if g not in cfg or cfg[g] is None]
    if missing:
        raise ConfigError(f"no option chosen for config group(s) {missing}; add e.g. {missing[0]}=<option>")
    top = _check_types(cfg)
    check_targets({g: OmegaConf.to_container(cfg[g], resolve=True) for g in COMPONENT_GROUPS})
    check_name("experiment_name", top.experiment_name, "an MLflow experiment name")
    if top.study is not None:
        check_name("study", top.study, "a study name")
    _require(top.seed >= 0, "seed", top.seed, "must be >= 0 (agent k uses seed + k)")
    _require(
        0 < top.max_memory_fraction <= 1,
        "max_memory_fraction",
        top.max_memory_fraction,
        "must be in (0, 1]: the share of the available memory a job may plan to use",
    )
    _require(top.num_seeds >= 1, "num_seeds", top.num_seeds, "must be >= 1 (agents trained in this process)")
    _require(
        top.population_size is None or 1 <= top.population_size <= top.num_seeds,
        "population_size",
        top.population_size,
        f"must be null or in [1, num_seeds = {top.num_seeds}] (rows trained at once; the other seeds queue)",
    )
    _require(top.torch_threads >= 1, "torch_threads", top.torch_threads, "must be >= 1")
    _require(
        top.precision in PRECISIONS,
        "precision",
        top.precision,
        f"must be one of {', '.join(PRECISIONS)} (bf16: the learner's matrix products in bfloat16)",
    )
    _require(
        top.objective in OBJECTIVES,
        "objective",
        top.objective,
        "must be 'iqm' or 'mean' (of the final greedy evals; maximise) or 'unsolved_then_core_s' (minimise)",
    )
    _check_budget(top)
    a = top.agent
    _require(0.0 <= a.gamma <= 1.0, "agent.gamma", a.gamma, "must be in [0, 1]")
    _require(a.batch_size >= 1, "agent.batch_size", a.batch_size, "must be >= 1")
    _require(a.learning_starts >= 0, "agent.learning_starts", a.learning_starts, "must be >= 0 env steps")
    _require(a.train_every >= 1, "agent.train_every", a.train_every, "must be >= 1 env steps")
    _require(a.gradient_steps >= 1, "agent.gradient_steps", a.gradient_steps, "must be >= 1")
    for key in ("grad_clip_value", "grad_clip_norm"):
        v = getattr(a, key)
        _require(v is None or v > 0, f"agent.{key}", v, "must be > 0 or null (no clipping)")
    _check_eval(top.eval)
    _check_logging(top.logging)
    check_device(top.device)
    _require(
        0 <= top.debug.nan_agent < top.num_seeds,
        "debug.nan_agent",
        top.debug.nan_agent,
        "must be an agent index",
    )
    every = top.checkpoint.every_env_steps
    _require(
        every is None or every >= 1, "checkpoint.every_env_steps", every, "must be >= 1 env steps or null"
    )
    every = top.divergence.check_every_env_steps
    _require(
        every is None or every >= 1,
        "divergence.check_every_env_steps",
        every,
        "must be >= 1 env steps or null (at every logging window)",
    )

    for group in COMPONENT_GROUPS:
        check_component_keys(cfg, group)
    collector_of(cfg.replay.get("_target_")).check_settings(top, cfg.replay)  # the keys it reads, or refuses
    lr = cfg.optimizer.get("lr")
    _require(lr is None or (_finite(lr) and lr > 0), "optimizer.lr", lr, "must be a finite number > 0")
    for key in ("eps", "weight_decay", "momentum", "alpha"):
        v = cfg.optimizer.get(key)
        _require(v is None or (_finite(v) and v >= 0), f"optimizer.{key}", v, "must be a finite number >= 0")
    if top.rows < top.num_seeds:
        _check_refilling(top, str(cfg.optimizer.get("_target_")))
    return top


def _check_refilling(top: TopLevel, optimizer: str) -> None:
    """A refilled row's optimiser steps on its own step count and lr: only the fast path's optimisers
    (``dqnrepro.fast.optimizers``) can."""
    rows = f"population_size ({top.population_size}) < num_seeds ({top.num_seeds})"
    if not optimizer.startswith("dqnrepro.fast.optimizers."):
        raise ConfigError(
            f"{rows} hands rows to new agents, which needs one optimiser step count per row: "
            f"optimizer._target_ ({optimizer}) must be one of dqnrepro.fast.optimizers (Adam, AdamW, "
            "RMSprop, RAdam; the optimizer group's options), or leave population_size at null"
        )
    if not top.fast_paths:
        raise ConfigError(
            f"{rows} needs fast_paths=true: a refilled row's optimiser steps on its own step count and lr, "
            "which only the fast path's optimisers do; set fast_paths=true or leave population_size at null"
        )
