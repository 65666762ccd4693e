"""Characterisation: existing presets train bit-identically across a change that is not about numerics.

A fingerprint holds, per agent, hashes of its final weights (online and target), optimiser state,
replay contents, exploration stream and per-episode returns, plus the population checkpoint's keys,
and, for the configs marked ``mlflow``, every metric key with its steps and values (timing metrics:
steps only) and the tag keys of the runs. Every change that an issue does not name as a change of
numerics must reproduce the reference commit's fingerprints (``reference_commit`` in
``fingerprints/characterisation.json``).

Fingerprints depend on the CPU's kernels and the library versions. Each config compares, on this
machine, with (tests/characterise.py): the entry recorded for this box; else the entry of its kind
(vendor, torch's kernel level, the instruction sets the kernels use, library versions), where the kinds'
boxes agree; else the reference computed here and now: the reference commit's code, in a git worktree,
fingerprints the same configs on this machine (about a minute; cached under build/characterisation/).
It never skips. The summary's "characterisation" section says which reference each config met and what
it cost. ``make characterise`` records this machine's entry from the reference commit, for committing;
``DQNREPRO_FINGERPRINT_SOURCE=computed`` compares with the computed reference even where an entry exists.

``fingerprints/old_checkpoint.pt`` is a population checkpoint written by the code before the redesign
(commit c35766e: the ``resumed`` config's checkpoint at env step 1500): it must resume with today's
code and finish exactly as the uninterrupted job does. ``fingerprints/old_unsent.json`` is an
``unsent.json`` of that code (its Tracker with every write held back, as during an outage, then
``_save_unsent``): it must still import. Neither is ever re-recorded.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from characterise import OUT, Entries, differences, load, machine_profile, recorded, reference_for
from dqnrepro.checkpoint import load_checkpoint
from dqnrepro.train import TrainResult

HERE = Path(__file__).resolve().parent / "fingerprints"
OLD_CHECKPOINT = HERE / "old_checkpoint.pt"
OLD_UNSENT = HERE / "old_unsent.json"
# the CPU that wrote old_checkpoint.pt: its weights and replay are that CPU's kernels' results, so only
# there does a job trained to env step 1500 reach the same state (elsewhere it must still resume)
OLD_CHECKPOINT_CPU = "Intel(R) Xeon(R) Processor | flags fc7df03f53a7 |"
TIMING = ("train/sps", "summary/wall_time_s", "summary/env_steps_per_s")  # the clock's, not the agent's

RESUMED = [
    "+experiment=cartpole_corrected",
    "experiment_name=cartpole",  # old_checkpoint.pt's name, from when these were `cartpole`'s settings
    "num_seeds=2",
    "budget.env_steps=3000",
    "replay.capacity=1000",  # the ring has wrapped by the checkpoint
    "network.hidden_sizes=[32,32]",  # a small fixture
    "checkpoint.every_env_steps=1500",
    "eval.every_env_steps=1000",
    "eval.episodes=3",
    "logging.train_every_env_steps=500",
]
CONFIGS: dict[str, tuple[list[str], bool]] = {  # name -> (overrides, fingerprint the MLflow runs too)
    # today's cartpole_corrected, recorded when it was the `cartpole` preset (the same settings)
    "cartpole_corrected": (["+experiment=cartpole_corrected", "num_seeds=3", "budget.env_steps=4000"], True),
    "cartpole_paper": (["+experiment=cartpole_paper", "num_seeds=2", "budget.episodes=40"], False),
    "ablation_all": (
        ["+experiment=cartpole_corrected", "+ablation=all", "num_seeds=2", "budget.env_steps=3000"],
        False,
    ),
    "minatar_dqn": (
        ["+experiment=minatar_dqn", "budget.env_steps=3000", "agent.learning_starts=1000"],
        False,
    ),
    # the side jobs: periodic evaluation, a diverging agent, periodic checkpoints, an lr schedule
    "side_jobs": (
        [
            # cartpole_tuned as it stood when the fingerprints were recorded, spelled out, so that
            # re-tuning the preset leaves this fixture as it was
            "+experiment=cartpole_corrected",
            "experiment_name=cartpole_tuned",
            "network.hidden_sizes=[64,64]",
            "replay.capacity=25000",
            "exploration.decay_steps=2000",
            "target_update.tau=0.01",
            "optimizer.lr=2.06e-3",
            "agent.gamma=0.98",
            "agent.learning_starts=500",
            "agent.double_dqn=true",
            "num_seeds=3",
            "budget.env_steps=3000",
            "eval.every_env_steps=1000",
            "eval.episodes=2",
            "debug.nan_weights_at_env_step=1700",
            "debug.nan_agent=1",
            "checkpoint.every_env_steps=1000",
            "logging.train_every_env_steps=500",
            "lr_schedule=linear",
            "lr_schedule.total_iters=1000",
        ],
        True,
    ),
    "resumed": (RESUMED, True),
}
# Keys of a population checkpoint that say where and when it was written, not what was learned (rng:
# the process-wide generators, which whatever ran before in the process moved; no job draws from them).
VOLATILE = ("config", "run_ids", "elapsed_s", "study", "rng")
# What later changes added beside the recorded state, none of it numerics, left out of the comparison:
# each agent's share of the job's CPU time and its time to solve (the checkpoint's keys and the summary
# metrics that hold them; timing, like TIMING's, which no two runs share).
ADDED_KEYS = ("cpu_share", "solve_times")
# tags added since the fingerprints were recorded: where a run came from (the results ledger's keys),
# not what it trained
ADDED_TAGS = ("variant_hash", "numerics", "cpu_model", "cpu_cores")
ADDED_METRICS = (
    "summary/core_s",
    "summary/time_to_solve_env_steps",
    "summary/time_to_solve_wall_s",
    "summary/time_to_solve_core_s",
)


def digest(value: Any) -> str:
    """A hash of a nested state: tensors and arrays by dtype, shape and bytes; other values by repr."""
    h = hashlib.sha256()

    def feed(v: Any) -> None:
        if isinstance(v, torch.Tensor):
            shape = v.shape
            v = v.detach().cpu().contiguous().reshape(-1)
            h.update(f"T{v.dtype}{tuple(shape)}".encode())
            h.update(v.view(torch.uint8).numpy().tobytes() if v.numel() else b"")
        elif isinstance(v, np.ndarray):
            h.update(f"A{v.dtype}{v.shape}".encode())
            h.update(np.ascontiguousarray(v).tobytes())
        elif isinstance(v, dict):
            for k in sorted(v, key=str):
                h.update(f"K{k!r}".encode())
                feed(v[k])
        elif isinstance(v, (list, tuple)):
            h.update(f"L{len(v)}".encode())
            for x in v:
                feed(x)
        else:
            h.update(f"V{v!r}".encode())

    feed(value)
    return h.hexdigest()[:20]


AGENT_STATE = ("online", "target", "optimizer", "lr_schedule", "replay", "exploration_rng")


def fingerprint(result: TrainResult, client=None) -> dict[str, Any]:
    agents = {}
    for a in result.agents:
        saved = load_checkpoint(a.checkpoint)
        returns = np.asarray(a.episode_returns, dtype=np.float64)
        agents[str(a.seed)] = {
            **{key: digest(saved[key]) for key in AGENT_STATE},
            "counters": [int(saved["env_step"]), int(saved["episodes"]), int(saved["updates"])],
            "checkpoint_keys": sorted(saved),
            "returns": digest(returns),
            "episodes": len(returns),
            "return_sum": float(returns.sum()),
            "final_eval_mean": a.final_eval_mean,
        }
    found = {"agents": agents, "failed": {str(s): r for s, r in result.failed.items()}}
    population = result.output_dir / "checkpoint.pt"
    if population.is_file():
        payload = load_checkpoint(population)
        found["population_keys"] = sorted(k for k in payload if k not in ADDED_KEYS)
    if client is not None:
        found["mlflow"] = {str(a.seed): mlflow_fingerprint(client, a.run_id) for a in result.agents}
    return found


def mlflow_fingerprint(client, run_id: str) -> dict[str, Any]:
    run = client.get_run(run_id)
    metrics = {}
    for key in sorted(k for k in run.data.metrics if k not in ADDED_METRICS):
        points = sorted((m.step, m.value) for m in client.get_metric_history(run_id, key))
        metrics[key] = digest([s for s, _ in points] if key in TIMING else points)
    tags = sorted(
        k
        for k in run.data.tags
        if (not k.startswith("mlflow.") or k == "mlflow.runName") and k not in ADDED_TAGS
    )
    return {"metrics": metrics, "tags": tags, "status": run.info.status}


def _compare(name: str, found: dict[str, Any], record_property) -> None:
    """``found`` against this machine's reference (``characterise.reference_for``), said in the summary.
    With DQNREPRO_FINGERPRINTS_OUT set (this file run as a reference commit's, by tests/characterise.py),
    the fingerprint is written there instead."""
    if os.environ.get(OUT):
        out = Path(os.environ[OUT])
        written = json.loads(out.read_text()) if out.is_file() else {}
        out.write_text(json.dumps({**written, name: found}, indent=1, sort_keys=True) + "\n")
        return
    reference = reference_for(name, found, load(), machine_profile())
    record_property("characterisation", f"{name}: compared with {reference.source}")
    assert found == reference.fingerprint, (
        f"{name} no longer trains as {reference.source}; it differs at: "
        + "; ".join(differences(found, reference.fingerprint))
    )


@pytest.mark.parametrize("name", [n for n in CONFIGS if n != "resumed"])
def test_presets_train_as_the_recorded_fingerprints(name, train, client, record_property):
    overrides, with_mlflow = CONFIGS[name]
    result = train(overrides)
    _compare(name, fingerprint(result, client if with_mlflow else None), record_property)


def _population_state(path: Path) -> dict[str, str]:
    payload = load_checkpoint(path)
    return {k: digest(v) for k, v in payload.items() if k not in VOLATILE + ADDED_KEYS}


def test_a_checkpoint_of_the_old_code_resumes_and_finishes_as_the_uninterrupted_job(
    train, client, tmp_path, record_property
):
    uninterrupted = train(RESUMED, study="uninterrupted")
    found = fingerprint(uninterrupted, client)
    # the job's last population checkpoint is the one of env step 1500: the same state, key for key
    new_checkpoint = uninterrupted.output_dir / "checkpoint.pt"
    old = load_checkpoint(OLD_CHECKPOINT)
    assert sorted(k for k in load_checkpoint(new_checkpoint) if k not in ADDED_KEYS) == sorted(old)
    assert old["env_step"] == 1500 and old["format_version"] == 1
    _compare("resumed", found, record_property)
    same_cpu = machine_profile()["machine_key"].startswith(OLD_CHECKPOINT_CPU)
    if same_cpu:
        assert _population_state(new_checkpoint) == _population_state(OLD_CHECKPOINT)

    job = tmp_path / "old-job"
    job.mkdir()
    shutil.copyfile(OLD_CHECKPOINT, job / "checkpoint.pt")
    # its MLflow runs live in the store that recorded it: resume without tracking
    resumed = train([*RESUMED, f"resume={job / 'checkpoint.pt'}", "logging.mlflow=false"], study="old")
    assert resumed.output_dir == job
    if same_cpu:
        assert fingerprint(resumed)["agents"] == found["agents"]
    else:  # another CPU continues the old state with its own kernels: it finishes, from where it left off
        assert [a.seed for a in resumed.agents] == [a.seed for a in uninterrupted.agents]
        for k, agent in enumerate(resumed.agents):
            before = old["history"][k][:, 1].numpy()  # the returns of the episodes the old code played
            assert agent.summary["env_steps"] == 3000 and len(agent.episode_returns) > len(before)
            assert np.array_equal(np.asarray(agent.episode_returns[: len(before)], dtype=float), before)


def test_an_unsent_file_of_the_old_code_still_imports(client, store_uri, tmp_path):
    record = json.loads(OLD_UNSENT.read_text())
    [(old_run, old)] = record["runs"].items()
    # the recording's run lives in another store: point the file at a fresh run and a local artifact
    experiment = client.create_experiment(f"unsent-{os.getpid()}-{tmp_path.name}")
    # as its job created it: the run's checkpoint tag names the folder the file lies in
    run_id = client.create_run(
        experiment, tags={"resume_checkpoint": str(tmp_path / "checkpoint.pt")}
    ).info.run_id
    artifact = tmp_path / "episodes.csv"
    artifact.write_text("episode,return\n0,10.0\n")
    old["artifacts"] = [[str(artifact), path] for _, path in old["artifacts"]]
    record["runs"] = {run_id: old}
    moved = tmp_path / "unsent.json"
    moved.write_text(json.dumps(record))

    from dqnrepro.tracking.unsent import import_unsent

    assert import_unsent(moved, store_uri) == 7
    run = client.get_run(run_id)
    assert [m.value for m in client.get_metric_history(run_id, "episode/return")] == [10.0, 11.0, 12.0]
    assert run.data.metrics["train/loss"] == 0.5
    # that code dropped set_tags writes from the file (it matched them by a bound method's identity)
    assert "checkpoint" not in old["tags"]
    assert run.data.tags["status_reason"] == "non-finite loss"
    assert run.info.status == "FAILED"
    assert [f.path for f in client.list_artifacts(run_id)] == ["episodes.csv"]


def test_entries_keep_by_kind_what_its_boxes_agree_on_and_by_box_the_rest():
    """Two boxes of one kind agree on one config and not on another; a box of no known kind keeps all."""
    a, b = {"x": "A"}, {"x": "B"}
    entries = Entries("c0ffee")
    entries = entries.with_machine("box1", "amd-avx2", {}, {"shared": a, "split": a})
    entries = entries.with_machine("box2", "amd-avx2", {}, {"shared": a, "split": b})
    entries = entries.with_machine("box3", None, {}, {"shared": b})
    assert entries.kinds == {"amd-avx2": {"shared": a}}
    assert {m: e["fingerprints"] for m, e in entries.machines.items()} == {
        "box1": {"split": a},
        "box2": {"split": b},
        "box3": {"shared": b},
    }
    assert entries.full("box2") == {"shared": a, "split": b}  # what was recorded for it, whole

    def where(machine: str, kind: str, name: str) -> str:
        found, source, this_box = recorded(entries, {"machine_key": machine, "kind_key": kind}, name)
        return "box" if this_box else "kind" if found is not None else "none"

    assert where("box2", "amd-avx2", "shared") == "box"  # a recorded box: its own entry, whole
    assert where("new box", "amd-avx2", "shared") == "kind"  # a new box of a known kind: the kind's
    assert where("new box", "amd-avx2", "split") == "none"  # where its kind's boxes differ: computed
    assert where("new box", "intel-amx", "shared") == "none"  # an unknown kind: computed
    # re-recording a box that now agrees with its kind on "split" gives the kind that config back
    again = entries.with_machine("box2", "amd-avx2", {}, {"shared": a, "split": a})
    assert again.kinds == {"amd-avx2": {"shared": a, "split": a}}
    assert again.machines["box1"]["fingerprints"] == {}


def test_a_failure_names_where_two_fingerprints_differ():
    found = {"agents": {"0": {"online": "1", "returns": "r"}, "1": {"online": "2"}}, "failed": {}}
    expected = {"agents": {"0": {"online": "9", "returns": "r"}}, "failed": {}}
    assert differences(found, expected) == ["agents.0.online: '1' != '9'", "agents.1: only in today"]
