"""A job's Hydra record, written once the job is accepted: a refused job leaves nothing behind.

Left to itself, Hydra makes a single run's ``hydra.run.dir``, writes ``.hydra/*.yaml`` there and opens the
job's log before the job has looked at anything; a job refused for a reason only it can judge (a store that
does not answer, a folder it cannot write, a checkpoint that does not fit, a run another job holds) would
leave that folder behind, and removing it afterwards could destroy a folder that was there before. So:

    defer_run_folder(config)   before Hydra runs the job (``sweep.SweepCallback.on_run_start``): the
                               job's folder is taken from ``hydra.run.dir`` and Hydra is given the folder
                               the command runs from, which exists: Hydra makes nothing
    run_folder()               that folder (None outside a deferred single run)
    run_folder_template()      ``hydra.run.dir`` as written (``resume=auto`` searches its fixed part)
    write_record(folder, ...)  the job accepted: ``.hydra/{config,hydra,overrides}.yaml`` in its folder,
                               as Hydra writes them (``conf/train.yaml`` sets ``hydra.output_subdir: null``)

The job's log is held in memory until then (``console.JobLog``).
"""

from __future__ import annotations

import os
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, read_write

from dqnrepro.files import atomic_write_text

_deferred: dict[str, str] = {}  # "folder", "template": this process's single run


def defer_run_folder(config: DictConfig) -> None:
    run = OmegaConf.to_container(config.hydra.run, resolve=False)
    assert isinstance(run, dict)
    template = run["dir"]
    _deferred["folder"] = os.path.abspath(str(config.hydra.run.dir))  # ${now:...} resolved once, here
    _deferred["template"] = str(template)
    with read_write(config.hydra.run):
        config.hydra.run.dir = os.getcwd()


def run_folder() -> str | None:
    return _deferred.get("folder")


def run_folder_template() -> str | None:
    return _deferred.get("template")


def write_record(folder: Path, task_config: dict, overrides: list[str]) -> None:
    """What Hydra writes in a job's folder (its ``output_subdir``), with the folder it would have made."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():  # run_training called from Python: no Hydra, no record
        return
    hydra_node = OmegaConf.to_container(HydraConfig.get(), resolve=False)
    assert isinstance(hydra_node, dict)
    if run_folder_template() is not None:
        hydra_node["run"]["dir"] = run_folder_template()
    hydra_node["runtime"]["output_dir"] = str(folder)
    record = folder / ".hydra"
    record.mkdir(exist_ok=True)
    atomic_write_text(record / "config.yaml", OmegaConf.to_yaml(OmegaConf.create(task_config)))
    atomic_write_text(record / "hydra.yaml", OmegaConf.to_yaml(OmegaConf.create({"hydra": hydra_node})))
    atomic_write_text(record / "overrides.yaml", OmegaConf.to_yaml(OmegaConf.create(overrides)))
