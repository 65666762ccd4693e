"""Preparing a job before its loop runs: validate the config, build every component (``build.py``),
decide where things go (the folder rules), find the checkpoint to resume (``resume.py``), and start
(or reopen) one MLflow run per agent, tagged.

Nothing is written and no run is touched until the config has been validated and every component
built; a resumed job's checkpoint is checked against this config before its runs are reopened.
"""

from __future__ import annotations

import errno
import json
import os
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from dqnrepro import NUMERICS_REVISION, __version__, registry
from dqnrepro.build import Components, build_components
from dqnrepro.checkpoint import POPULATION_CHECKPOINT
from dqnrepro.config.schema import LoggingSettings, TopLevel
from dqnrepro.config.trained import trained_config
from dqnrepro.config.variant import NON_VARIANT_KEYS, is_under
from dqnrepro.console import note, open_job_log
from dqnrepro.errors import ConfigError
from dqnrepro.fast import tracker_process
from dqnrepro.files import JOB_IN_FOLDER, JobLock, atomic_write_text, remove_temporaries
from dqnrepro.hydra_folder import write_record
from dqnrepro.identity import variant_hash
from dqnrepro.resume import RESUME_MAY_DIFFER, config_differences, load_resume
from dqnrepro.sweep import SweepContext
from dqnrepro.tracking import NullTracker, RunTracker, Tracker, redact_overrides, resolve_tracking_uri
from dqnrepro.tracking.provenance import git_state, machine_state
from dqnrepro.tracking.writes import flatten
from dqnrepro.uris import without_credentials


@dataclass
class Job:
    """Where a job's things go and who its agents are; fixed once the job is prepared."""

    settings: TopLevel  # the config's plain sections, typed (frozen: config.trained derived them once)
    name: str  # the MLflow experiment
    study: str
    variant: str
    resolved: dict  # the config as trained, without hydra's section (config.trained's record, as logged)
    seeds: list[int]  # agent k trains seed seeds[k]
    out: Path  # absolute
    tracker: RunTracker
    resumed: dict | None = None  # the population checkpoint this job continues
    locks: list[JobLock] = field(default_factory=list)  # held for the job's life: its folder's, its runs'
    run_tags: dict[int, dict[str, str]] = field(default_factory=dict)  # seed -> its run's tags, to start it
    sweep: SweepContext | None = None  # the sweep it is one of: its runs are named by what sets it apart
    job_num: int | None = None  # its number in the sweep

    @property
    def display_name(self) -> str:
        """How the job is shown (progress bar): its experiment, and in a sweep its number and what sets
        it apart (at most 48 characters)."""
        if self.sweep is None:
            return self.name
        label = self.sweep.job_label(self.variant)
        shown = f"{self.name} #{self.job_num}" + (f" {label}" if label else "")
        return shown if len(shown) <= 48 else shown[:45] + "..."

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

    def reopen_runs(self) -> dict[int, dict[str, float]]:
        """A resumed job continues its agents' MLflow runs: the unfinished ones go back to RUNNING (a
        queued seed has no run yet: it starts when the seed takes a row). Returns the runs that FINISHED
        after the checkpoint was written, seed -> its metrics: their agents keep those results."""
        assert self.resumed is not None
        done = {int(k) for k in self.resumed["results"]} | {int(k) for k in self.resumed["failed_agents"]}
        started = {s: r for s, r in zip(self.seeds, self.resumed["run_ids"], strict=True) if r}
        reopen = [s for k, s in enumerate(self.seeds) if k not in done and s in started]
        queued = any(k not in done and s not in started for k, s in enumerate(self.seeds))
        for seed in reopen:  # one live job per run, whatever folder it is resumed from
            self.hold_run(seed, started[seed])
        finished = self.tracker.attach(started, reopen=reopen, study=self.study, queued=queued)
        open_job_log(self.out)  # accepted: its log goes on in its own folder
        return finished

    def start_agent_runs(self, seeds: list[int]) -> None:
        """Start the MLflow runs of ``seeds`` (tagged, with every parameter and the config files)."""
        names = [run_name(self.name, self.variant, s, self.sweep) for s in seeds]
        try:
            runs = self.tracker.start_runs(
                seeds, names, [self.run_tags[s] for s in seeds], flatten(self.resolved)
            )
        except ConfigError as err:  # the runs already created end FAILED, now or through unsent.json
            unsent = self.tracker.close(self.out / "unsent.json", give_up=lambda: True)
            where = (
                f"; the runs already started are marked FAILED in {unsent} (import it later)"
                if unsent
                else ""
            )
            raise ConfigError(f"{err}{where}") from None
        for seed in seeds:
            self.hold_run(seed, runs[seed])  # a new run: no other job can hold it yet
            self.tracker.log_artifact(seed, self.out / "config.yaml")
            self.tracker.log_artifact(seed, self.out / "overrides.yaml")

    def hold_run(self, seed: int, run_id: str) -> None:
        """This job trains ``run_id`` until it ends: refused while another live job does (a resume of a
        copy of this folder, say). Nothing to hold without MLflow."""
        if isinstance(self.tracker, NullTracker):
            return
        lock = JobLock.for_run(self.tracker.tracking_uri, run_id)
        if not lock.acquire():
            raise ConfigError(
                f"resume: run {run_id} (seed {seed}) is being trained by another job now (resumed from "
                "another folder: a copy of this one?); one job per run: wait for that job to end or stop it"
            )
        self.locks.append(lock)

    @property
    def checkpoint_path(self) -> Path:
        return self.out / POPULATION_CHECKPOINT


RUN_LABEL_CHARS = 64  # of what sets a run apart in its name; the rest said as "+N more"
SHORT_SECTIONS = ("agent.", "budget.", "eval.", "logging.", "checkpoint.")  # shown by their keys alone


def run_name(experiment: str, variant: str, seed: int, sweep: SweepContext | None = None) -> str:
    """``cartpole/env_steps=3000 learner=qr/seed0``: the preset, the overrides that set the job apart from
    it (in a sweep, from the launch's shared ones; the preset itself and bookkeeping left out), shortened,
    and the seed. A resumed job keeps its runs and their names."""
    overrides = sweep.job_label(variant).split() if sweep is not None else variant.split()
    shown = []
    for o in overrides:
        key, _, value = o.lstrip("+~").partition("=")
        if key == "experiment" or o == "default":
            continue
        short = next((key[len(p) :] for p in SHORT_SECTIONS if key.startswith(p)), key)
        shown.append(f"{short}={value}")
    label = ""
    for i, part in enumerate(shown):
        more = f" +{len(shown) - i} more"
        if len(label) + len(part) + 1 > RUN_LABEL_CHARS - (len(more) if i < len(shown) - 1 else 0):
            label += more
            break
        label = f"{label} {part}".strip()
    return f"{experiment}/{label}/seed{seed}" if label else f"{experiment}/seed{seed}"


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
    trained = trained_config(cfg, overrides)  # the config's forms, each derived once and never rewritten
    overrides = redact_overrides(overrides)  # what is logged and saved of them: no store's password
    settings, resolved = trained.settings, trained.resolved
    torch.set_num_threads(settings.torch_threads)
    torch.set_flush_denormal(settings.flush_denormal)
    device = torch.device(settings.device)
    seeds = [settings.seed + k for k in range(settings.num_seeds)]
    components = build_components(trained.composed, settings, seeds, device)

    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    name = settings.experiment_name
    study = sweep.study if sweep else settings.study or f"{name}-{stamp}"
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
    lock = None
    if resumed is not None:  # the resumed job's own folder, runs and study
        out, study = resumed["path"].parent, resumed["study"]
        lock = _lock_folder(out, f"resume ({settings.resume})")
    else:
        out = Path(settings.output_dir or output_dir or Path.cwd() / "outputs" / name / stamp).resolve()
        _check_output_folder(out, resolved, again=settings.resume == "auto")
    _check_writable(out)
    # the store is checked before the folder is made
    tracker = _open_tracker(tracking_uri, name, logging, settings.fast_paths)
    _check_writable(out, make=True)
    lock = lock or _lock_folder(out, "output_dir")
    remove_temporaries(out)  # a killed writer's, now that this job alone may write here
    variant = variant_of([o for o in overrides if not o.startswith("resume=")])
    job = Job(settings, name, study, variant, resolved, seeds, out, tracker, resumed, [lock], sweep=sweep)
    job.job_num = job_num
    job.run_tags = _run_tags(job, [o for o in overrides if not o.startswith("resume=")], sweep, job_num)
    if resumed is None:
        _start_runs(job, overrides)
    else:
        for seed in seeds:  # links planted in the folder are refused before any run reopens
            job.agent_dir(seed, make=False)
    # a resumed job reopens its runs once its checkpoint has been loaded (job.reopen_runs)
    return job, components


def _open_tracker(
    tracking_uri: str, name: str, logging: LoggingSettings, fast_paths: bool = True
) -> RunTracker:
    """MLflow's client for the job's runs: in a process of its own (``fast.tracker_process``) or in this
    one."""
    if not logging.mlflow:
        tracker_process.discard()  # one started before the config was read is not needed
        return NullTracker()
    args = (tracking_uri, name, logging.flush_every_s, logging.server_wait_s, logging.locked_store_wait_s)
    if tracker_process.should_use(logging.mlflow_process, fast_paths):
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
    planted = sorted(
        p.name for p in folder.iterdir() if p.is_symlink() and (p.name in HYDRA_OWN or p.suffix == ".log")
    )
    if planted:
        raise ConfigError(
            f"output_dir ({str(folder)!r}) holds links where the job writes its log and Hydra's record "
            f"({', '.join(planted)}): nothing is written through a planted link; remove them or choose "
            "another folder"
        )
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


def _lock_folder(folder: Path, key: str) -> JobLock:
    """The job's hold on its folder, for its whole life; refused while another job holds it."""
    lock = JobLock.for_folder(folder)
    try:
        taken = lock.acquire()
    except OSError as err:
        raise ConfigError(f"{key}: {str(folder)!r} cannot be locked for this job ({err})") from None
    if not taken:
        raise ConfigError(
            f"{key}: {str(folder)!r} is in use: {JOB_IN_FOLDER}; wait for that job to end or stop it (it "
            "checkpoints on SIGTERM), then resume; one job per folder"
        )
    return lock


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
    if job.resolved.get("smoke") is True:  # a check that a preset runs, never a result: reports leave it out
        extra["smoke"] = "true"
    source = {**git_state(), **machine_state()}
    used = registry.plugins_used(job.resolved)
    if used:  # the plugins whose components the job names: distribution, version, commit
        source["plugins"] = json.dumps(used, separators=(",", ":"))[:5000]
    return {
        s: {
            "study": job.study,
            "variant": job.variant,
            "variant_hash": variant_hash(job.resolved),
            "seed": str(s),
            "agent_index": str(k),
            "num_seeds": str(len(job.seeds)),
            "dqnrepro_version": __version__,
            "numerics": str(NUMERICS_REVISION),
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
    write_record(job.out, job.resolved, overrides)  # accepted: Hydra's record and the log in its folder
    open_job_log(job.out)
    note(
        f"job {job.display_name}: study {job.study}, seeds {job.seeds}, folder {job.out}, store "
        f"{without_credentials(resolve_tracking_uri(job.settings.tracking_uri))}, variant {job.variant}"
    )
