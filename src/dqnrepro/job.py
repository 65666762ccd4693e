"""Preparing a job before its loop runs: validate the config, build every component, decide where
things go, find the checkpoint to resume, and start (or reopen) one MLflow run per agent.

Nothing is written and no run is touched until the config has been validated and every component
built; a resumed job's checkpoint is checked against this config before its runs are reopened.
"""

from __future__ import annotations

import errno
import itertools
import json
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from hydra.utils import get_class
from omegaconf import DictConfig, OmegaConf

from dqnrepro import __version__, tracker_process
from dqnrepro.checkpoint import (
    POPULATION_CHECKPOINT,
    CheckpointError,
    atomic_write_text,
    auto_checkpoint_candidates,
    check_population_payload,
    config_differences,
    is_under,
    read_population_checkpoint,
)
from dqnrepro.config import (
    ConfigError,
    LoggingSettings,
    TopLevel,
    apply_command_line_choices,
    build,
    default_config,
    validate,
)
from dqnrepro.envs import EnvSpec
from dqnrepro.evaluation import Evaluator
from dqnrepro.exploration import ExplorationSchedule
from dqnrepro.learners import PopulationLearner
from dqnrepro.memory import check_memory
from dqnrepro.networks import flatten_parameters
from dqnrepro.replay import ReplayMemory
from dqnrepro.reward_clip import RewardTransform
from dqnrepro.seeding import numpy_generators, stream_seed, torch_generators
from dqnrepro.sweep import SweepContext
from dqnrepro.target_update import TargetUpdate
from dqnrepro.tracking import NullTracker, RunTracker, Tracker, flatten, git_state, resolve_tracking_uri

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
    # videos of the final evaluation: what is recorded, never what is played
    "eval.video",
    "eval.video_episodes",
    "eval.video_max_frames",
    "eval.video_max_width",
)
# Overrides left out of the `variant` tag: the bookkeeping, the seeds (and how many train at once) and
# flush_denormal.
NON_VARIANT_KEYS = ("seed", "num_seeds", "population_size", "flush_denormal", *BOOKKEEPING_KEYS)
# What a resumed run may change.
RESUME_MAY_DIFFER = (*BOOKKEEPING_KEYS, "hydra")


@dataclass
class Newcomer:
    """What a queued seed starts from when it takes a row: exactly what it would be built with alone."""

    online: torch.Tensor  # its initial weights, one flat row of the learner
    noise_generator: torch.Generator | None  # a noisy network's stream
    tau_generator: torch.Generator | None  # IQN's sampled fractions' stream
    replay_generator: np.random.Generator  # its replay's sampling stream


@dataclass
class Components:
    """Everything the loop calls, built from the config groups before any run starts."""

    spec: EnvSpec
    envs: gym.vector.VectorEnv
    n_actions: int
    learner: PopulationLearner
    replay: ReplayMemory
    exploration: ExplorationSchedule
    target_update: TargetUpdate
    reward_clip: RewardTransform
    explore_rngs: list[np.random.Generator]
    evaluator: Evaluator
    device: torch.device
    newcomer: Callable[[int], Newcomer]  # seed -> what it starts from in a refilled row


@dataclass
class Job:
    """Where a job's things go and who its agents are; fixed once the job is prepared."""

    settings: TopLevel
    name: str  # the MLflow experiment
    study: str
    variant: str
    resolved: dict  # the config as trained, without hydra's section
    seeds: list[int]  # agent k trains seed seeds[k]
    out: Path  # absolute
    tracker: RunTracker
    resumed: dict | None = None  # the population checkpoint this job continues
    run_tags: dict[int, dict[str, str]] = field(default_factory=dict)  # seed -> its run's tags, to start it

    def agent_dir(self, seed: int, make: bool = True) -> Path:
        """``<out>/seed<N>``, made if missing. A link there is refused, never followed: the folder may have
        come from someone else (a resumed job's), and its files would land wherever the link points."""
        folder = self.out / f"seed{seed}"
        if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
            raise ConfigError(
                f"output_dir: {str(folder)!r} is a link or a file, not the job's own folder: a job never "
                "writes through a link inside its folder; remove it, or resume a copy of the folder"
            )
        if make:
            folder.mkdir(exist_ok=True)
        return folder

    def reopen_runs(self) -> None:
        """A resumed job continues its agents' MLflow runs: the unfinished ones go back to RUNNING (a
        queued seed has no run yet: it starts when the seed takes a row)."""
        assert self.resumed is not None
        done = {int(k) for k in self.resumed["results"]} | {int(k) for k in self.resumed["failed_agents"]}
        started = {s: r for s, r in zip(self.seeds, self.resumed["run_ids"], strict=True) if r}
        self.tracker.attach(
            started, reopen=[s for k, s in enumerate(self.seeds) if k not in done and s in started]
        )

    def start_agent_runs(self, seeds: list[int]) -> None:
        """Start the MLflow runs of ``seeds`` (tagged, with every parameter and the config files)."""
        names = [f"{self.name}/seed{s}" for s in seeds]
        try:
            self.tracker.start_runs(seeds, names, [self.run_tags[s] for s in seeds], flatten(self.resolved))
        except ConfigError as err:  # the runs already created end FAILED, now or through unsent.json
            unsent = self.tracker.close(self.out / "unsent.json", give_up=lambda: True)
            where = (
                f"; the runs already started are marked FAILED in {unsent} (import it later)"
                if unsent
                else ""
            )
            raise ConfigError(f"{err}{where}") from None
        for seed in seeds:
            self.tracker.log_artifact(seed, self.out / "config.yaml")
            self.tracker.log_artifact(seed, self.out / "overrides.yaml")

    @property
    def checkpoint_path(self) -> Path:
        return self.out / POPULATION_CHECKPOINT


def _torch_dtype(np_dtype: np.dtype) -> torch.dtype:
    return torch.from_numpy(np.zeros(0, dtype=np_dtype)).dtype


def build_components(
    cfg: DictConfig, settings: TopLevel, seeds: list[int], device: torch.device
) -> Components:
    """Instantiate every group; runtime facts (spaces, K, device, RNG streams) passed as keyword arguments.
    Envs, evaluation envs and exploration streams are one per seed; the learner and the replay hold the
    ``settings.rows`` first seeds' rows (the others take a row when one is free: ``newcomer``)."""
    K, agent, rows = len(seeds), settings.agent, settings.rows
    first = seeds[:rows]
    spec: EnvSpec = build(cfg, "env")
    render_mode = "rgb_array" if settings.eval.video else None  # evaluation envs render for eval.video
    probe = spec.make(
        render_mode
    )  # one env's spaces size the memory estimate before K envs and tensors exist
    if render_mode:
        check_rendering(probe, spec.id)
    space = probe.observation_space
    assert isinstance(probe.action_space, gym.spaces.Discrete) and isinstance(space, gym.spaces.Box)
    head = learner_network_settings(cfg)  # a distributional learner's atoms, IQN's embedding
    check_memory(cfg, settings, space.shape, space.dtype, int(probe.action_space.n), spec.frame_stack, head)
    probe.close()
    envs = spec.make_vector(K)
    obs_space, action_space = envs.single_observation_space, envs.single_action_space
    assert isinstance(obs_space, gym.spaces.Box) and isinstance(action_space, gym.spaces.Discrete)
    obs_shape, n_actions = tuple(obs_space.shape), int(action_space.n)

    def make_network(agent_seeds: list[int]) -> torch.nn.Module:
        return build(
            cfg,
            "network",
            obs_shape=obs_shape,
            n_actions=n_actions,
            num_agents=len(agent_seeds),
            init_generators=torch_generators(agent_seeds, "network"),
            **head,
        ).to(device)

    network = make_network(first)
    try:
        learner = build(
            cfg,
            "learner",
            network=network,
            make_optimizer=build(cfg, "optimizer"),
            loss=build(cfg, "loss"),
            make_lr_schedule=build(cfg, "lr_schedule"),
            gamma=agent.gamma,
            double_dqn=agent.double_dqn,
            bootstrap_on_truncation=agent.bootstrap_on_truncation,
            grad_clip_value=agent.grad_clip_value,
            grad_clip_norm=agent.grad_clip_norm,
            noise_generators=torch_generators(first, "noise"),
            tau_generators=torch_generators(first, "taus"),
            precision=settings.precision,
        )
    except ConfigError as err:  # the optimiser and its schedule are built inside the learner
        raise ConfigError(f"learner, optimizer or lr_schedule: {err}") from None
    replay = build(
        cfg,
        "replay",
        num_agents=rows,
        obs_shape=obs_shape,
        obs_dtype=_torch_dtype(obs_space.dtype),
        device=device,
        sample_generators=numpy_generators(first, "replay"),
        gamma=agent.gamma,
        frame_stack=spec.frame_stack,
    )
    evaluator = Evaluator(
        [spec.make(render_mode) for _ in range(K)],
        [stream_seed(s, "eval") for s in seeds],
        numpy_generators(seeds, "eval"),
        obs_shape,
        obs_space.dtype,
        device,
    )
    return Components(
        spec,
        envs,
        n_actions,
        learner,
        replay,
        build(cfg, "exploration"),
        build(cfg, "target_update"),
        build(cfg, "reward_clip"),
        numpy_generators(seeds, "exploration"),
        evaluator,
        device,
        lambda seed: Newcomer(
            flatten_parameters(make_network([seed])).detach()[0],
            torch_generators([seed], "noise")[0],
            torch_generators([seed], "taus")[0],
            numpy_generators([seed], "replay")[0],
        ),
    )


def check_rendering(env: gym.Env, env_id: str) -> None:
    """eval.video needs the env to render: refused now, before any run starts, if it cannot."""
    try:
        env.reset(seed=0)
        frame = env.render()
    except gym.error.DependencyNotInstalled as err:
        raise ConfigError(
            f"eval.video (true): {env_id} cannot render ({err}); `make install` installs Gymnasium's "
            "rendering extras, or set eval.video=false"
        ) from None
    if not isinstance(frame, np.ndarray) or frame.ndim != 3:
        raise ConfigError(f"eval.video (true): {env_id} renders no RGB frames; set eval.video=false")


def learner_network_settings(cfg: DictConfig) -> dict[str, int]:
    """What the learner needs of the network (``PopulationLearner.network_settings``): {} for one output
    per action (the network is then built exactly as before distributional learners existed)."""
    settings = OmegaConf.to_container(cfg.learner, resolve=True)
    assert isinstance(settings, dict)
    learner_class = get_class(str(settings.pop("_target_")))
    if not (isinstance(learner_class, type) and issubclass(learner_class, PopulationLearner)):
        raise ConfigError(f"learner._target_ ({learner_class!r}) is not a PopulationLearner")
    try:
        network_settings = learner_class.network_settings(**{str(k): v for k, v in settings.items()})
    except (TypeError, ValueError) as err:
        raise ConfigError(f"learner.{err}") from None
    own_loss = getattr(learner_class, "OWN_LOSS", None)
    if own_loss and OmegaConf.to_container(cfg.loss, resolve=True) != default_config()["loss"]:
        raise ConfigError(
            f"loss ({OmegaConf.to_container(cfg.loss)}) does not apply to learner {learner_class.__name__}, "
            f"whose loss is its own ({own_loss}); leave the loss group at its default"
        )
    return network_settings


def variant_of(overrides: list[str]) -> str:
    """The overrides that define what the agents learn (seed and bookkeeping left out), last one per key."""
    by_key = {}
    for o in overrides:
        key = o.split("=", 1)[0].lstrip("+~")
        if not is_under(key, NON_VARIANT_KEYS):
            by_key[key] = o
    return " ".join(sorted(by_key.values())) or "default"


def prepare_job(
    cfg: DictConfig,
    overrides: list[str],
    output_dir: str | Path | None = None,
    sweep: SweepContext | None = None,
    job_num: int | None = None,
) -> tuple[Job, Components]:
    """Validate, build, decide the output folder and the runs; MLflow runs start only once all of that
    worked. Inside a sweep, the runs join the sweep's study and nest under its parent run."""
    cfg = apply_command_line_choices(cfg, overrides)
    settings = validate(cfg)
    torch.set_num_threads(settings.torch_threads)
    torch.set_flush_denormal(settings.flush_denormal)
    device = torch.device(settings.device)
    seeds = [settings.seed + k for k in range(settings.num_seeds)]
    components = build_components(cfg, settings, seeds, device)

    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    name = settings.experiment_name
    study = sweep.study if sweep else settings.study or f"{name}-{stamp}"
    resolved = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(resolved, dict)
    resolved.pop("hydra", None)
    tracking_uri = resolve_tracking_uri(settings.tracking_uri)
    logging = settings.logging
    resumed = load_resume(
        settings.resume,
        resolved,
        tracking_uri if logging.mlflow else None,
        name,
        len(seeds),
        settings.output_dir,
    )
    if resumed is not None:  # the resumed job's own folder, runs and study
        out, study = resumed["path"].parent, resumed["study"]
    else:
        out = Path(settings.output_dir or output_dir or Path.cwd() / "outputs" / name / stamp).resolve()
        _check_output_folder(out, resolved, again=settings.resume == "auto")
    _check_writable(out)
    tracker = _open_tracker(tracking_uri, name, logging)  # the store is checked before the folder is made
    _check_writable(out, make=True)
    variant = variant_of([o for o in overrides if not o.startswith("resume=")])
    job = Job(settings, name, study, variant, resolved, seeds, out, tracker, resumed)
    job.run_tags = _run_tags(job, [o for o in overrides if not o.startswith("resume=")], sweep, job_num)
    if resumed is None:
        _start_runs(job, overrides)
    else:
        for seed in seeds:  # links planted in the folder are refused before any run reopens
            job.agent_dir(seed, make=False)
    # a resumed job reopens its runs once its checkpoint has been loaded (job.reopen_runs)
    return job, components


def _open_tracker(tracking_uri: str, name: str, logging: LoggingSettings) -> RunTracker:
    """MLflow's client for the job's runs: in a process of its own (``tracker_process``) or in this one."""
    if not logging.mlflow:
        tracker_process.discard()  # one started before the config was read is not needed
        return NullTracker()
    args = (tracking_uri, name, logging.flush_every_s, logging.server_wait_s, logging.locked_store_wait_s)
    if tracker_process.should_use(logging.mlflow_process):
        return tracker_process.TrackerProcess(*args)
    tracker_process.discard()
    return Tracker(*args)


HYDRA_OWN = (".hydra",)  # what Hydra writes in a job's folder before the job runs, besides its *.log


def _check_output_folder(folder: Path, resolved: dict, again: bool) -> None:
    """A new job writes only into an empty folder (or Hydra's fresh run folder): never over another
    job's files or anything else. ``again`` (resume=auto that found no checkpoint): the same job's
    earlier attempt, whose config.yaml is this config, may be there."""
    if not folder.is_dir():
        return
    present = sorted(p.name for p in folder.iterdir() if p.name not in HYDRA_OWN and p.suffix != ".log")
    if not present:
        return
    if again and (folder / "config.yaml").is_file() and not (folder / "config.yaml").is_symlink():
        saved = OmegaConf.to_container(OmegaConf.load(folder / "config.yaml"))
        if isinstance(saved, dict) and not config_differences(saved, resolved, RESUME_MAY_DIFFER):
            return
    raise ConfigError(
        f"output_dir ({str(folder)!r}) already holds {', '.join(present[:5])}"
        f"{' and more' if len(present) > 5 else ''}: a new job never writes over another job's or your "
        "files; choose an empty or new folder, or resume=<its checkpoint.pt> to continue the job there"
    )


def _check_writable(folder: Path, make: bool = False) -> None:
    """The folder, or the nearest folder above it that exists, takes a file (probed); ``make``: create it.
    Checked before the store is opened, made after, so a refusal of either leaves nothing behind."""
    try:
        if make:
            folder.mkdir(parents=True, exist_ok=True)
        existing = next(p for p in (folder, *folder.parents) if p.exists())
        if not existing.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, f"{existing} is a file")
        probe = existing / f".dqnrepro-write-test-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise ConfigError(
            f"output_dir ({str(folder)!r}) is not writable ({err.strerror or err}): choose "
            "output_dir=<a folder you can write>"
        ) from None


def _run_tags(
    job: Job, overrides: list[str], sweep: SweepContext | None, job_num: int | None
) -> dict[int, dict[str, str]]:
    """Per seed, the tags its run starts with."""
    extra = {"mlflow.parentRunId": sweep.parent_run_id} if sweep else {}
    if job_num is not None:
        extra["hydra.job.num"] = str(job_num)
    extra["resume_checkpoint"] = str(job.checkpoint_path)
    source = git_state()
    return {
        s: {
            "study": job.study,
            "variant": job.variant,
            "seed": str(s),
            "agent_index": str(k),
            "num_seeds": str(len(job.seeds)),
            "dqnrepro_version": __version__,
            "overrides": " ".join(overrides)[:5000],
            **source,
            **extra,
        }
        for k, s in enumerate(job.seeds)
    }


def _start_runs(job: Job, overrides: list[str]) -> None:
    """Write the job's config files and start the runs of the agents that hold a row from the start
    (a queued seed's run starts when it takes one)."""
    atomic_write_text(job.out / "config.yaml", OmegaConf.to_yaml(OmegaConf.create(job.resolved)))
    atomic_write_text(job.out / "overrides.yaml", OmegaConf.to_yaml(OmegaConf.create(overrides)))
    job.start_agent_runs(job.seeds[: job.settings.rows])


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
        else:
            path = _checkpoint_of_run(resume, tracking_uri)
        return _checked_resume(path, resolved, num_agents, defaults)
    roots = auto_resume_roots(name, output_dir, resolved)
    for path in auto_checkpoint_candidates(roots, resolved, RESUME_MAY_DIFFER, defaults):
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
    payload = read_population_checkpoint(path, __version__)
    check_population_payload(payload, path, num_agents)
    if payload.get("finished") or _metadata(path).get("finished"):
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
        for template in (hydra_node["run"]["dir"], hydra_node["sweep"]["dir"]):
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


def _metadata(checkpoint: Path) -> dict:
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
