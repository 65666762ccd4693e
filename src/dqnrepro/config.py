"""Validation right after composition: a bad value stops the program before anything is built or logged.

Two layers: the plain sections (``budget``, ``agent``, ``eval``, ``logging`` and the top-level keys)
are checked against typed dataclasses (unknown keys and wrong types) and then against their allowed
ranges; component groups (``network``, ``replay``, ``learner``, ...) are checked against their
constructor's parameters (unknown keys, and each value against the parameter's annotation with
pydantic, strictly but for two stated coercions: an int where a float is expected, a list where a tuple
is), and their own constructors check ranges when they are built (see ``build``).
Every message names the key, the value and what is allowed.
"""

from __future__ import annotations

import difflib
import functools
import math
import os
import re
import types
import typing
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import torch
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import DictConfig, ListConfig, OmegaConf, open_dict
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException
from pydantic import ConfigDict, TypeAdapter, ValidationError

from dqnrepro import plugins, registry
from dqnrepro.collection import collector_of
from dqnrepro.config_files import CONF_DIR  # package data; the checkout's conf/ links to it
from dqnrepro.errors import ConfigError
from dqnrepro.uris import MLFLOW_TABLES, check_sqlite_owner, parse_store, without_credentials

COMPONENT_GROUPS = registry.FAMILIES  # one config group per component family


# groups of presets, chosen with +group=...
PRESET_GROUPS = ("experiment", "ablation", "rainbow_ablation", "hparams_search")


def resolve_target(key: str, target: Any, family: str | None = None) -> Any:
    """The registered component ``target`` (the value of ``key``) names, of ``family`` (a group's own
    ``_target_``) or of any family (one nested in a component's settings): ``registry.lookup``. Nothing
    a config names is imported by its text; an unregistered name is refused with the registered ones."""
    return registry.lookup(target, family, key)


def check_targets(node: Any, key: str = "") -> None:
    """Every ``_target_`` of a config, at every depth (a component's keyword arguments are instantiated
    too), names a registered component: a group's own of that group's family (``resolve_target``)."""
    with_objects(node, key)


def with_objects(node: Any, key: str = "") -> Any:
    """``node`` with every ``_target_`` replaced by the registered object it names (checked as
    ``check_targets`` says), so that building never imports anything by a config's text."""
    if isinstance(node, dict):
        out = {}
        for k, v in node.items():
            path = f"{key}.{k}" if key else str(k)
            if k == "_target_":
                group = key if key in registry.FAMILIES else None  # a group's own target: its family's
                out[k] = resolve_target(path, v, group)
            else:
                out[k] = with_objects(v, path)
        return out
    if isinstance(node, list):
        return [with_objects(v, f"{key}[{i}]") for i, v in enumerate(node)]
    return node


# Where a job runs and how it reports, never what it learns.
BOOKKEEPING_KEYS = (
    "study",
    "tracking_uri",
    "output_dir",
    "device",
    "torch_threads",
    "objective",
    "logging",
    "resume",
    "checkpoint",
    "divergence",
    "max_memory_fraction",
    "ray_accept_exposure",
    "plan",
    # videos of the final evaluation: what is recorded, never what is played
    "eval.video",
    "eval.video_episodes",
    "eval.video_max_frames",
    "eval.video_max_width",
    "eval.keep_best",  # which policy is kept besides the last, never what is learned
)
# Overrides left out of the `variant` tag: the bookkeeping, the seeds (and how many train at once),
# flush_denormal and fast_paths (how the same update is computed, not which).
NON_VARIANT_KEYS = (
    "seed",
    "num_seeds",
    "population_size",
    "flush_denormal",
    "fast_paths",
    *BOOKKEEPING_KEYS,
)


def settings_text(resolved: dict, left_out: tuple[str, ...]) -> str:
    """The resolved config as sorted JSON, without the dotted keys ``left_out`` (and what is under them)."""
    import json

    def kept(section: dict, prefix: str = "") -> dict:
        out = {}
        for key, value in section.items():
            dotted = f"{prefix}{key}"
            if not is_under(dotted, left_out):
                out[key] = kept(value, f"{dotted}.") if isinstance(value, dict) else value
        return out

    return json.dumps(kept(resolved), sort_keys=True, default=str)


def is_under(key: str, sections: tuple[str, ...]) -> bool:
    """``key`` (dotted) is one of ``sections`` or inside one: "logging.progress" is under "logging"."""
    return any(key == s or key.startswith(f"{s}.") for s in sections)


def apply_command_line_choices(
    cfg: DictConfig, overrides: list[str], conf_dir: Path = CONF_DIR
) -> DictConfig:
    """A group option chosen on the command line starts from that option's own defaults.

    Hydra merges an experiment preset's settings for a group (e.g. the paper's ``optimizer.lr``) into
    whatever option ends up in that group, so ``+experiment=cartpole_paper target_update=hard`` would
    carry the paper's ``tau`` into the hard update. Here the chosen option is reloaded from its YAML,
    and only the command line's own ``group.key=value`` overrides are applied on top.
    """
    parsed = OverridesParser.create().parse_overrides(overrides)
    for o in parsed:  # a group option is a file name in conf/<group>/, never a path
        if o.key_or_group in (*COMPONENT_GROUPS, *PRESET_GROUPS) and isinstance(o.value(), str):
            check_name(o.key_or_group, str(o.value()), f"an option in conf/{o.key_or_group}/")
    chosen = {
        o.key_or_group: o.value()
        for o in parsed
        if o.key_or_group in COMPONENT_GROUPS and isinstance(o.value(), str) and not o.is_delete()
    }
    if not chosen:
        return cfg
    cfg = cfg.copy()
    for group, option in chosen.items():
        node = OmegaConf.load(option_file(group, str(option), conf_dir))
        for o in parsed:
            if o.key_or_group.startswith(f"{group}.") and not o.is_delete():
                OmegaConf.update(
                    node, o.key_or_group[len(group) + 1 :], o.value(), merge=True, force_add=True
                )
        with open_dict(cfg):
            cfg[group] = node
    return cfg


# smoke=true: any preset in seconds, to check that it runs (never a result): 300 env steps per agent,
# 150-step episodes, one eval episode; and the store's collector's own (collectors.Collector.SMOKE): a
# 2,000-transition replay (an Atari preset otherwise allocates Nature's 1M frames) and 20 single updates
# of 32 from env step 280, or a rollout of one step per env.
SMOKE_SETTINGS = {
    "budget.env_steps": 300,
    "budget.episodes": None,
    "budget.stop_when_solved": False,
    "env.max_episode_steps": 150,
    "eval.episodes": 1,
    "eval.every_env_steps": None,
    "logging.train_every_env_steps": 50,
    "checkpoint.every_env_steps": None,
}


def apply_smoke(cfg: DictConfig) -> DictConfig:
    """``smoke=true``: the job's settings cut to a run of seconds (``SMOKE_SETTINGS``), whatever the
    preset; the rest (networks, learner, env and its preprocessing) stays the preset's."""
    if not cfg.get("smoke"):
        return cfg
    cfg = cfg.copy()
    collector = collector_of(OmegaConf.select(cfg, "replay._target_"))
    for key, value in {**SMOKE_SETTINGS, **collector.SMOKE}.items():
        OmegaConf.update(cfg, key, value, merge=True, force_add=True)
    return cfg


@dataclass
class Budget:
    env_steps: int | None = None  # env steps per agent
    episodes: int | None = None  # episodes per agent
    # an agent ends when a periodic greedy evaluation (eval.every_env_steps) first reaches stop_score,
    # then gets its final evaluation as any agent does
    stop_when_solved: bool = False
    # the periodic eval's mean that stops it; None: the env's solved_score. A higher bar trades later
    # stops for fewer agents stopped on a lucky evaluation that their final one, on fresh episodes, misses
    stop_score: float | None = None


@dataclass
class AgentSettings:
    gamma: float = 0.99
    batch_size: int = 64
    learning_starts: int = 1000  # env steps
    train_every: int = 1  # env steps between learning phases
    gradient_steps: int = 1  # gradient updates per learning phase
    double_dqn: bool = False
    bootstrap_on_truncation: bool = True
    grad_clip_value: float | None = None
    grad_clip_norm: float | None = 10.0


@dataclass
class EvalSettings:
    episodes: int = 10
    epsilon: float = 0.0
    every_env_steps: int | None = None
    video: bool = False  # record the first episodes of each agent's final evaluation as a GIF
    video_episodes: int = 1
    video_max_frames: int = 1_000  # per video: a longer episode's video stops there
    video_max_width: int = 320  # pixels: larger frames are scaled down, tiny ones (MinAtar) up
    keep_best: bool = False  # seed<N>/best_policy.pt: the policy at its best periodic evaluation


@dataclass
class LoggingSettings:
    train_every_env_steps: int = 1000
    flush_every_s: float = 10.0
    server_wait_s: float = 60.0  # at the end, how long to keep retrying an unreachable tracking server
    locked_store_wait_s: float = 60.0  # how long a write waits for a SQLite store another process locked
    progress: bool = True
    mlflow: bool = True
    mlflow_process: str = "auto"  # where MLflow runs: MLFLOW_PROCESS below


@dataclass
class CheckpointSettings:
    every_env_steps: int | None = 10_000  # population checkpoints (null: only on a stop signal)


@dataclass
class DivergenceSettings:
    # env steps between checks that every agent's weights are finite (an agent that fails it is FAILED,
    # the others go on); null: at every logging window, on the window's mean loss and Q-value
    check_every_env_steps: int | None = None


@dataclass
class DebugSettings:
    nan_weights_at_env_step: int | None = None  # fault injection: set one agent's weights to NaN then
    nan_agent: int = 0  # (agent index); what a diverging agent looks like, for tests


# logging.mlflow_process: "separate", the job's MLflow client in a process of its own (its import overlaps
# the job's start-up); "inline", in the job's process; "auto", separate unless MLflow is imported already
MLFLOW_PROCESS = ("auto", "separate", "inline")
OBJECTIVES = ("iqm", "mean", "unsolved_then_core_s")  # what a job returns to a sweeper
PRECISIONS = ("fp32", "bf16")  # the `precision` key's options


@dataclass
class TopLevel:
    experiment_name: str = "default"
    study: str | None = None
    seed: int = 0
    num_seeds: int = 1
    population_size: int | None = None  # rows trained at once (null: num_seeds); the rest queue for a row
    device: str = "cpu"
    torch_threads: int = 1
    flush_denormal: bool = True
    precision: str = "fp32"  # bf16: the learner's matrix products in bfloat16 (opt-in; changes numerics)
    fast_paths: bool = True  # false: the plain torch / MLflow paths the fast ones are tested against
    tracking_uri: str | None = None
    output_dir: str | None = None
    objective: str = "iqm"
    resume: str | None = None
    ray_accept_exposure: bool = False  # a local Ray sweep outside a loopback-only network namespace
    plan: bool = False  # estimate the launch's cost (plan.py) and exit before anything is written
    smoke: bool = False  # cut the job to seconds (SMOKE_SETTINGS): does the preset run at all
    max_memory_fraction: float = 0.8  # refuse a job whose estimated memory exceeds this share of what is free
    budget: Budget = field(default_factory=Budget)
    agent: AgentSettings = field(default_factory=AgentSettings)
    eval: EvalSettings = field(default_factory=EvalSettings)
    logging: LoggingSettings = field(default_factory=LoggingSettings)
    checkpoint: CheckpointSettings = field(default_factory=CheckpointSettings)
    divergence: DivergenceSettings = field(default_factory=DivergenceSettings)
    debug: DebugSettings = field(default_factory=DebugSettings)

    @property
    def rows(self) -> int:
        """S, the agents trained at once: ``population_size``, or every seed."""
        return self.num_seeds if self.population_size is None else self.population_size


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


JOB_FILES = ("config.yaml", "overrides.yaml", "checkpoint.pt", "checkpoint.json", "unsent.json")


OPTUNA_TABLES = {"studies", "trials", "version_info"}  # what every Optuna RDB storage holds


# Resolvers that read only the config itself (or the clock): every value of a job is logged, so one read
# from outside it (oc.env: the environment) would log what was never meant to be; a shell variable on the
# command line ($SECRET, expanded by the shell) is the explicit way to pass one.
CONFIG_RESOLVERS = {"oc.select", "oc.dict.keys", "oc.dict.values", "oc.create", "oc.deprecated", "now"}
RESOLVER = re.compile(r"\$\{\s*([A-Za-z_][\w.]*)\s*:")


def check_resolvers(config: DictConfig) -> None:
    """Every value outside ``hydra`` uses only ``CONFIG_RESOLVERS``; another (``oc.env``, ``oc.decode``,
    a custom one) is refused naming the key, before anything resolves it."""

    def walk(node: Any, where: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, f"{where}.{k}" if where else str(k))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                walk(v, f"{where}[{i}]")
        elif isinstance(node, str):
            for name in RESOLVER.findall(node):
                if name not in CONFIG_RESOLVERS:
                    raise ConfigError(
                        f"{where} ({node[:80]!r}) reads ${{{name}:...}}, from outside the config; every "
                        "value is logged, so give the value itself (a shell variable on the command "
                        "line, e.g. study=$MY_STUDY, is the explicit way)"
                    )

    raw = OmegaConf.to_container(config, resolve=False)
    assert isinstance(raw, dict)
    walk({k: v for k, v in raw.items() if k != "hydra"}, "")
    uri = config.get("tracking_uri")
    if isinstance(uri, str) and without_credentials(uri) != uri:
        raise ConfigError(
            "tracking_uri holds a user and password in a config file, which Hydra would save with the "
            "job: set MLFLOW_TRACKING_USERNAME and MLFLOW_TRACKING_PASSWORD instead (docs/tracking.md)"
        )


def check_stores(config: DictConfig) -> None:
    """Every store the job would write, parsed once (``uris.parse_store``) and, for an SQLite file, its
    real file checked to be empty, new or the owner's: the MLflow store (``MLFLOW_TRACKING_URI``, else
    ``tracking_uri``) and an Optuna sweeper's ``storage``."""
    for key, text in (
        ("MLFLOW_TRACKING_URI", os.environ.get("MLFLOW_TRACKING_URI")),
        ("tracking_uri", None if os.environ.get("MLFLOW_TRACKING_URI") else config.get("tracking_uri")),
    ):
        if text:
            store = parse_store(str(text), key)
            if store.sqlite_file is not None:
                _owned(store.sqlite_file, MLFLOW_TABLES, key, "MLflow")
    storage = OmegaConf.select(config, "hydra.sweeper.storage", default=None)
    if storage:
        store = parse_store(str(storage), "hydra.sweeper.storage")
        if store.sqlite_file is not None:
            _owned(store.sqlite_file, OPTUNA_TABLES, "hydra.sweeper.storage", "Optuna")


def _owned(path: Path, tables: set[str], key: str, owner: str) -> None:
    try:
        check_sqlite_owner(path, tables, key, owner)
    except OSError as err:
        if "locked" in str(err):  # another job writes it now: it is a store in use, the store's wait is ahead
            return
        raise ConfigError(f"{key}: {err}; it is left as it is: give a new file or an {owner} store") from None


def check_before_hydra(config: DictConfig, run_dir: bool = True) -> None:
    """What must hold before Hydra writes anything (its run folder, ``.hydra/`` and its log): every value
    resolves (an unknown interpolation is named, not a traceback), the experiment and study are names,
    and, for a single run, ``hydra.run.dir`` is neither planted with links where Hydra writes nor another
    job's folder (unless this job resumes, which may reuse a fixed run folder)."""
    check_resolvers(config)
    for key in config:
        if key == "hydra":
            continue
        try:  # each section in place: its interpolations may name any other section (${budget.env_steps})
            node = config[key]
            if isinstance(node, DictConfig | ListConfig):
                OmegaConf.to_container(node, resolve=True)
        except OmegaConfBaseException as err:
            where = str(getattr(err, "full_key", "") or key)
            first = str(getattr(err, "msg", err)).splitlines()[0]
            raise ConfigError(f"{where}: {first}; fix or remove the interpolation") from None
    for key, what in (("experiment_name", "an MLflow experiment name"), ("study", "a study name")):
        value = config.get(key)
        if value is not None:
            check_name(key, str(value), what)
    check_stores(config)
    plugins.conf_dirs()  # an option name two installed plugins (or a plugin and dqnrepro) claim
    registry.load()  # the components, a plugin's too: one that fails to import is refused here
    task = OmegaConf.select(config, "hydra.overrides.task")  # each group as the job will build it
    chosen = apply_command_line_choices(config, [str(o) for o in task]) if task else config
    for group in COMPONENT_GROUPS:  # each group's keys declared settings of its component, of their types
        if group in chosen:
            check_component_keys(chosen, group)
    if run_dir and all(group in chosen for group in COMPONENT_GROUPS):
        job = OmegaConf.masked_copy(chosen, [str(k) for k in chosen if k != "hydra"])
        validate(apply_smoke(job))  # a single run's whole config: refused before Hydra makes its folder
    if OmegaConf.select(config, "hydra.job.chdir") is True:
        raise ConfigError(
            "hydra.job.chdir (true): a job would run inside its output folder and put a store of its own "
            "there (dqnrepro makes every path absolute and keeps your folder); leave hydra.job.chdir=false"
        )
    if not run_dir:
        return
    folder = Path(str(OmegaConf.select(config, "hydra.run.dir")))
    hydra_files = [
        folder / ".hydra",
        *(folder / ".hydra" / f"{n}.yaml" for n in ("config", "hydra", "overrides")),
    ]
    planted = [p for p in [*hydra_files, *folder.glob("*.log")] if p.is_symlink()]
    if planted:
        raise ConfigError(
            f"hydra.run.dir ({str(folder)!r}) holds links where Hydra writes "
            f"({', '.join(p.name for p in planted)}): nothing is written through a planted link; remove "
            "them or choose another folder"
        )
    held = [n for n in JOB_FILES if (folder / n).exists()] + [p.name for p in folder.glob("seed*")]
    if held and not config.get("resume"):
        raise ConfigError(
            f"hydra.run.dir ({str(folder)!r}) is another job's folder (it holds "
            f"{', '.join(sorted(held)[:4])}): Hydra would write its .hydra/ and log over that job's; leave "
            "hydra.run.dir at its default (a new folder), or resume=<its checkpoint.pt> to continue that job"
        )


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_deletions(overrides: list[str]) -> None:
    """``~group.key`` would leave a component's setting to its class default without a word (and log no
    value for it): refused, naming it; set the value instead."""
    for o in overrides:
        key = o.split("=", 1)[0]
        if key.startswith("~") and key[1:].split(".")[0] in COMPONENT_GROUPS and "." in key:
            raise ConfigError(
                f"{key}: a component's setting is not deleted (its class's default would be used and no "
                f"value logged); set it instead, e.g. {key[1:]}=<value>"
            )


def _require(ok: bool, key: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{key} ({value!r}) {allowed}")


def _check_types(cfg: DictConfig) -> TopLevel:
    container = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(container, dict)
    plain = {k: v for k, v in container.items() if k not in COMPONENT_GROUPS}
    plain.pop("hydra", None)
    try:
        typed = OmegaConf.merge(OmegaConf.structured(TopLevel), plain)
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


def check_component_keys(cfg: DictConfig, group: str) -> None:
    """Every key of ``cfg[group]`` is a declared setting of its component (``registry.declared_settings``:
    its constructor's keywords, ``**kwargs`` followed up its base classes) and of the declared type; the
    loop's runtime facts (``RUNTIME_ARGS``) are not set in YAML."""
    node = cfg[group]
    target = node.get("_target_")
    if target is None:
        raise ConfigError(f"{group} has no _target_; choose one of the options in conf/{group}/")
    fn = resolve_target(f"{group}._target_", target, group)
    declared, closed = registry.declared_settings(fn)
    settings = [str(k) for k in node if not str(k).startswith("_")]
    own = sorted(k for k in declared if k not in RUNTIME_ARGS and k != "params")
    allowed = ", ".join(own) or "none (its settings come from agent.* and the other groups)"
    for key in settings:
        if closed and key not in declared:
            close = difflib.get_close_matches(key, own, n=1)
            guess = f"did you mean {group}.{close[0]}? " if close else ""
            raise ConfigError(f"{group}.{key} is not a setting of {target}; {guess}allowed: {allowed}")
        if key in RUNTIME_ARGS:
            raise ConfigError(
                f"{group}.{key} is set by the loop at build time (from agent.* or the other groups), "
                f"not in {group}; allowed here: {allowed}"
            )
    values = OmegaConf.to_container(node, resolve=True)
    assert isinstance(values, dict)
    for key in settings:
        hint = declared[key].hint if key in declared else None
        if hint is not None and not _conforms(hint, values[key]):
            raise ConfigError(
                f"{group}.{key} ({values[key]!r}) must be {_describe(hint)} "
                f"(the type of {target}'s {key}, declared by {declared[key].declared_by})"
            )


@functools.cache
def _adapter(hint: Any) -> TypeAdapter:
    return TypeAdapter(hint, config=ConfigDict(arbitrary_types_allowed=True))


def _conforms(hint: Any, value: Any) -> bool:
    """Strict pydantic validation, with the two stated coercions: pydantic's strict mode already takes
    an int for a float; a YAML list stands for a tuple."""
    try:
        adapter = _adapter(hint)
    except Exception:  # an annotation pydantic cannot express: the constructor checks it
        return True
    candidates = [value, tuple(value)] if isinstance(value, list) else [value]
    for candidate in candidates:
        try:
            adapter.validate_python(candidate, strict=True)
            return True
        except ValidationError:
            continue
    return False


def _describe(hint: Any) -> str:
    """``float | None`` -> 'float or null'; ``Sequence[int]`` -> 'a list of int'."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in args)
    if hint is type(None):
        return "null"
    if origin is typing.Literal:
        return f"one of {list(args)}"
    if origin is not None and args:
        inner = ", ".join(_describe(a) for a in args if a is not Ellipsis)
        return f"a list of {inner}" if origin is not dict else f"a mapping of {inner}"
    return getattr(hint, "__name__", str(hint))


# Facts known only at run time, passed by the loop as keyword arguments (never set in YAML).
RUNTIME_ARGS = (
    "obs_shape",
    "n_actions",
    "num_agents",
    "init_generators",
    "obs_dtype",
    "device",
    "sample_generators",
    "gamma",
    "frame_stack",
    "envs_per_agent",  # env.num_envs, for the replay's stretch per env
    # the learner's: built networks and optimiser factories, and the shared agent.* settings
    "network",
    "make_optimizer",
    "make_lr_schedule",
    "total_updates",  # an lr schedule over the budget: the gradient updates an agent's budget holds
    "loss",
    "double_dqn",
    "bootstrap_on_truncation",
    "grad_clip_value",
    "grad_clip_norm",
    "agent_streams",  # the learner's per-agent random streams by name (a noisy network's, its own)
    "precision",  # the top-level key: the learner's products in float32 or bfloat16
    "fast_paths",  # the top-level key: the hand-written backward where the network and loss offer it
    "tau_embedding_dim",  # IQN's embedding of those fractions, the learner's choice
    "atoms",  # a network's outputs per action, the learner's choice (learner.num_atoms, ...)
)


def build(cfg: DictConfig, group: str, **runtime: Any) -> Any:
    """Instantiate ``cfg[group]``; a constructor's ValueError becomes a ConfigError naming ``group.key``."""
    node = OmegaConf.to_container(cfg[group], resolve=True)
    try:  # every _target_ as its registered object: nothing is imported by the config's text
        built = instantiate(with_objects(node, group), _convert_="all", **runtime)
    except InstantiationException as err:
        cause = err.__cause__
        if isinstance(cause, ConfigError):
            raise cause from None
        if isinstance(cause, (ValueError, TypeError)):
            raise ConfigError(f"{group}.{cause}") from None
        raise
    assert isinstance(node, dict)
    return registry.check_interface(group, built, f"{group}._target_ ({node.get('_target_')})")


def option_file(group: str, option: str, conf_dir: Path = CONF_DIR) -> Path:
    """The file of ``group=option``: the project's, else an installed plugin's (``plugins.conf_dirs``)."""
    folders = [conf_dir, *(p.path for p in plugins.conf_dirs())] if conf_dir == CONF_DIR else [conf_dir]
    for folder in folders:
        if (folder / group / f"{option}.yaml").is_file():
            return folder / group / f"{option}.yaml"
    return conf_dir / group / f"{option}.yaml"  # Hydra has refused it by the time this is asked


def default_config(conf_dir: Path = CONF_DIR) -> dict[str, Any]:
    """The config with no preset and no override (``conf/train.yaml`` and the options its defaults list
    picks), unresolved: what a key absent from an older checkpoint's config meant."""
    root = OmegaConf.to_container(OmegaConf.load(conf_dir / "train.yaml"), resolve=False)
    assert isinstance(root, dict)
    root.pop("hydra", None)
    for entry in root.pop("defaults", []):
        if isinstance(entry, dict):
            for group, option in entry.items():
                if group in COMPONENT_GROUPS:
                    root[group] = OmegaConf.to_container(OmegaConf.load(conf_dir / group / f"{option}.yaml"))
    return {str(k): v for k, v in root.items()}
