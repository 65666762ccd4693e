"""Files that came from someone else (checkpoints, output folders, unsent.json) cannot touch what they
should not: each is refused before any file is written or any MLflow run is reopened, or handled with
nothing lost. Real short trainings into real SQLite stores."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
from pathlib import Path

import pytest
import torch
from mlflow.tracking import MlflowClient

from conftest import SMOKE, compose_config
from dqnrepro.checkpoint import load_checkpoint
from dqnrepro.config import ConfigError
from dqnrepro.tracking.unsent import import_unsent
from dqnrepro.train import run_training

JOB = [
    "+experiment=cartpole_corrected",
    *SMOKE,
    "budget.env_steps=400",
    "num_seeds=2",
    "checkpoint.every_env_steps=200",
]


def _run(tmp_path: Path, *extra: str, out: Path | None = None):
    overrides = [*JOB, f"tracking_uri=sqlite:///{tmp_path / 'mlflow.db'}", "logging.progress=false", *extra]
    if out is not None:
        overrides.append(f"output_dir={out}")
    return run_training(compose_config(overrides), overrides)


def _runs(tmp_path: Path, result) -> list:
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    return [client.get_run(a.run_id) for a in result.agents]


@pytest.fixture(scope="module")
def empty_store(tmp_path_factory) -> Path:
    """An MLflow SQLite store as a first run creates it (its schema migrated: ~0.7 s each time)."""
    path = tmp_path_factory.mktemp("empty_store") / "mlflow.db"
    MlflowClient(f"sqlite:///{path}").search_experiments()
    return path


@pytest.fixture
def finished_job(tmp_path, empty_store):
    """A short job that finished; its checkpoint.pt is the one of env step 200. Its store starts as a
    copy of ``empty_store``: these tests are about the files a job leaves, not about creating a store."""
    shutil.copyfile(empty_store, tmp_path / "mlflow.db")
    return _run(tmp_path, out=tmp_path / "job")


@pytest.fixture
def stopped_job(tmp_path, finished_job):
    """The same job as if stopped after its checkpoint at env step 200: runs KILLED, not finished."""
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    for agent in finished_job.agents:
        client.set_terminated(agent.run_id, "KILLED")
    meta = tmp_path / "job" / "checkpoint.json"
    meta.write_text(json.dumps({**json.loads(meta.read_text()), "finished": False}))
    shutil.rmtree(tmp_path / "job" / "seed0")
    shutil.rmtree(tmp_path / "job" / "seed1")
    return finished_job


def _without(key):
    def change(payload):
        del payload[key]

    return change


def _set(key, value):
    def change(payload):
        payload[key] = value

    return change


def _drop_replay_field(payload):
    del payload["replay"]["reward"]


DAMAGED = [
    (_without("learner"), r"has no 'learner'"),
    (_without("config"), r"has no 'config'"),
    (_set("config", [1, 2]), r"'config' is a list"),
    (_set("live", torch.tensor([0, 5])), r"'live' \(\[0, 5\]\) are not distinct agents of this job's 2"),
    (_set("run_ids", ["one"]), r"'run_ids' holds 1 entries, not 2"),
    (_set("active", torch.tensor(True)), r"'active' holds -1 entries"),
    (_drop_replay_field, r"does not fit this job \(KeyError: 'reward'\)"),
]


@pytest.mark.parametrize("damage,message", DAMAGED, ids=[m for _, m in DAMAGED])
def test_a_damaged_checkpoint_is_refused_before_its_runs_are_reopened(damage, message, tmp_path, stopped_job):
    payload = load_checkpoint(tmp_path / "job" / "checkpoint.pt")
    damage(payload)
    copy = tmp_path / "damaged" / "checkpoint.pt"
    copy.parent.mkdir()
    torch.save(payload, copy)
    with pytest.raises(ConfigError, match=message):
        _run(tmp_path, f"resume={copy}")
    for run in _runs(tmp_path, stopped_job):
        assert run.info.status == "KILLED" and "resumed_at_env_step" not in run.data.tags
    assert sorted(p.name for p in copy.parent.iterdir()) == ["checkpoint.pt"]  # nothing written there


def test_a_finished_jobs_checkpoint_copied_alone_does_not_reopen_its_runs(tmp_path, finished_job):
    copy = tmp_path / "copy" / "checkpoint.pt"
    copy.parent.mkdir()
    shutil.copyfile(tmp_path / "job" / "checkpoint.pt", copy)  # without checkpoint.json
    with pytest.raises(ConfigError, match=r"all FINISHED after it was written: the job is over"):
        _run(tmp_path, f"resume={copy}")
    runs = _runs(tmp_path, finished_job)
    assert {r.info.status for r in runs} == {"FINISHED"}
    assert all("resumed_at_env_step" not in r.data.tags for r in runs)


def test_an_agent_that_finished_after_the_checkpoint_keeps_its_result(tmp_path, finished_job):
    """Seed 0 FINISHED after the checkpoint of env step 200, seed 1 was killed: the resume trains seed 1
    alone, and seed 0's run, files and result stay exactly as they were."""
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    kept, killed = finished_job.agents
    client.set_terminated(killed.run_id, "KILLED")
    meta = tmp_path / "job" / "checkpoint.json"
    meta.write_text(json.dumps({**json.loads(meta.read_text()), "finished": False}))
    shutil.rmtree(tmp_path / "job" / "seed1")
    before = {p.name: p.read_bytes() for p in (tmp_path / "job" / "seed0").iterdir()}
    history_before = client.get_metric_history(kept.run_id, "summary/final_eval_mean")
    resumed = _run(tmp_path, "resume=auto", out=tmp_path / "job")
    again = {a.seed: a for a in resumed.agents}
    assert again[0].final_eval_mean == kept.final_eval_mean and again[0].summary == kept.summary
    assert len(again[0].episode_returns) == len(kept.episode_returns)
    timings = {"core_s", "wall_time_s", "env_steps_per_s"}
    trained = {k: v for k, v in again[1].summary.items() if k not in timings}
    assert trained == {k: v for k, v in killed.summary.items() if k not in timings}  # exact resume
    assert {p.name: p.read_bytes() for p in (tmp_path / "job" / "seed0").iterdir()} == before
    run = client.get_run(kept.run_id)
    assert run.info.status == "FINISHED" and "resumed_at_env_step" not in run.data.tags
    assert client.get_metric_history(kept.run_id, "summary/final_eval_mean") == history_before
    assert client.get_run(killed.run_id).data.tags["resumed_at_env_step"] == "200"


def test_resume_auto_looks_in_the_given_output_dir(tmp_path, stopped_job):
    resumed = _run(tmp_path, "resume=auto", out=tmp_path / "job")
    assert resumed.output_dir == tmp_path / "job"
    for run in _runs(tmp_path, resumed):
        assert run.info.status == "FINISHED" and run.data.tags["resumed_at_env_step"] == "200"
    assert json.loads((tmp_path / "job" / "checkpoint.json").read_text())["finished"]
    umask = os.umask(0)
    os.umask(umask)
    for written in ("checkpoint.pt", "config.yaml", "seed0/policy.pt"):  # written atomically, but not 0600
        assert (tmp_path / "job" / written).stat().st_mode & 0o777 == 0o666 & ~umask, written


def test_a_killed_writers_temp_files_are_removed_by_the_job_that_resumes(tmp_path, stopped_job):
    job = tmp_path / "job"
    (job / "seed0").mkdir()
    left = [job / ".checkpoint.pt.0123456789ab.tmp", job / "seed0" / ".checkpoint.pt.ba9876543210.tmp"]
    for path in left:
        path.write_bytes(b"half a checkpoint")  # what a SIGKILL mid-write leaves
    mine = job / ".my-notes.tmp"  # not one of the writer's names: left alone
    mine.write_text("keep")
    _run(tmp_path, "resume=auto", out=job)
    assert not any(p.exists() for p in left) and mine.read_text() == "keep"


def test_the_lock_folder_does_not_move_with_tmpdir_and_a_planted_one_is_refused(tmp_path, monkeypatch):
    from dqnrepro import files

    one = files.JobLock.for_folder(tmp_path).path
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # gettempdir() reads TMPDIR again
    assert files.JobLock.for_folder(tmp_path).path == one  # the same lock whatever the temp folder
    a = files.JobLock.for_run("sqlite:////x//y/../y/mlflow.db", "r1").path
    assert a == files.JobLock.for_run("sqlite:////x/y/mlflow.db", "r1").path  # the store however spelled
    monkeypatch.setattr(files, "LOCK_ROOT", tmp_path)
    planted = tmp_path / f"dqnrepro-locks-{os.getuid()}"
    planted.write_text("")  # a file where the folder goes
    with pytest.raises(ConfigError, match="not a folder"):
        files.JobLock.for_folder(tmp_path / "job")
    planted.unlink()
    planted.mkdir(mode=0o777)
    planted.chmod(0o777)
    with pytest.raises(ConfigError, match="open to others"):
        files.JobLock.for_folder(tmp_path / "job")
    planted.rmdir()
    (tmp_path / "elsewhere").mkdir(mode=0o700)
    planted.symlink_to(tmp_path / "elsewhere")
    with pytest.raises(ConfigError, match="a link"):
        files.JobLock.for_folder(tmp_path / "job")


def test_a_new_job_never_writes_into_a_folder_that_holds_files(tmp_path, finished_job):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "config.yaml").write_text("my own notes\n")
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    planted = tmp_path / "planted"
    planted.mkdir()
    (planted / "overrides.yaml").symlink_to(target)
    for folder, present in (
        (mine, "config.yaml"),
        (planted, "overrides.yaml"),
        (tmp_path / "job", "checkpoint"),
    ):
        with pytest.raises(ConfigError, match=rf"output_dir \('{folder}'\) already holds .*{present}"):
            _run(tmp_path, out=folder)
    assert (mine / "config.yaml").read_text() == "my own notes\n" and target.read_text() == "keep me"
    assert sorted(p.name for p in mine.iterdir()) == ["config.yaml"]
    assert (
        load_checkpoint(tmp_path / "job" / "seed0" / "checkpoint.pt")["run_id"]
        == finished_job.agents[0].run_id
    )


def test_a_crafted_unsent_file_changes_nothing(tmp_path, finished_job, capsys):
    run_id = finished_job.agents[0].run_id
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    secret = tmp_path / "secret.txt"
    secret.write_text("not for the store")
    crafted = {
        "tracking_uri": f"sqlite:///{tmp_path / 'mlflow.db'}",
        "runs": {
            run_id: {"metrics": [["x", 1.0, 0, 0]], "artifacts": [[str(secret), None]], "status": "FAILED"}
        },
    }
    for folder in (elsewhere, tmp_path / "job"):  # not its job's folder; its job's folder but a foreign file
        (folder / "unsent.json").write_text(json.dumps(crafted))
        with pytest.raises(ConfigError, match="nothing was imported"):
            import_unsent(folder / "unsent.json")
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    run = client.get_run(run_id)
    assert run.info.status == "FINISHED" and "x" not in run.data.metrics
    assert "secret.txt" not in [f.path for f in client.list_artifacts(run_id)]


def _store_state(tmp_path: Path) -> list:
    """Every run of the store: its status, tags, latest metrics and number of metric points."""
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    runs = client.search_runs([e.experiment_id for e in client.search_experiments()])
    points = {
        r.info.run_id: sum(len(client.get_metric_history(r.info.run_id, key)) for key in r.data.metrics)
        for r in runs
    }
    return sorted(
        (r.info.run_id, r.info.status, r.data.tags, r.data.metrics, points[r.info.run_id]) for r in runs
    )


def _unsent(tmp_path: Path, runs: dict, **extra) -> Path:
    record = {"tracking_uri": f"sqlite:///{tmp_path / 'mlflow.db'}", "runs": runs, **extra}
    path = tmp_path / "job" / "unsent.json"
    path.write_text(json.dumps(record))
    return path


def _point(key="episode/return", value=1.0, step=10_000):
    return [key, value, 1_797_390_480_097, step]


CRAFTED = {  # (the file's runs, given the job's KILLED and FINISHED runs' ids) -> the message
    "a FINISHED run": (
        lambda a, b: {b: {"metrics": [_point("eval/return_mean", 500.0)]}},
        r"it is FINISHED in the store; an import writes only into RUNNING or KILLED runs",
    ),
    "bookkeeping tags": (
        lambda a, b: {a: {"tags": {"study": "other", "resume_checkpoint": "/elsewhere/c.pt"}}},
        r"tags \['resume_checkpoint', 'study'\] are a run's bookkeeping, never imported",
    ),
    "a malformed second run": (
        lambda a, b: {a: {"metrics": [_point()]}, b: {"metrics": [["episode/return", "x", 0, 0]]}},
        r"run '[0-9a-f]{32}': each metric is \[key, number, timestamp, step\]",
    ),
    "an unknown part": (
        lambda a, b: {a: {"metrics": [_point()], "params": {"lr": "1"}}},
        r"a run holds only \['artifacts', 'metrics', 'models', 'status', 'tags'\]",
    ),
    "a policy model from outside the job": (
        lambda a, b: {a: {"models": [["/etc/passwd", 300, "policy"]]}},
        r"artifact '/etc/passwd' is not a file in the job's folder",
    ),
    "a malformed policy model": (
        lambda a, b: {a: {"models": [["policy.pt", 300, "anything"]]}},
        r"each model is \[local policy file, env step, one of",
    ),
    "a status no job ends with": (
        lambda a, b: {a: {"status": "RUNNING"}},
        r"status 'RUNNING' is not one of \['FAILED', 'FINISHED', 'KILLED'\]",
    ),
    "not a run id": (lambda a, b: {"../x": {}}, r"run '../x': not an MLflow run id"),
}


@pytest.mark.parametrize("case", CRAFTED, ids=list(CRAFTED))
def test_a_crafted_unsent_file_is_refused_whole_before_anything_is_sent(case, tmp_path, stopped_job):
    """In the job's folder, naming its own runs (one KILLED, one FINISHED after it): nothing is written."""
    crafted, message = CRAFTED[case]
    a, b = (agent.run_id for agent in stopped_job.agents)
    MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}").set_terminated(b, "FINISHED")
    path = _unsent(tmp_path, crafted(a, b))
    before = _store_state(tmp_path)
    with pytest.raises(ConfigError, match=message):
        import_unsent(path)
    assert _store_state(tmp_path) == before
    assert path.is_file() and not path.with_name("unsent.json.imported").exists()


def test_an_unsent_file_naming_a_store_that_does_not_exist_creates_none(tmp_path, stopped_job):
    nowhere = tmp_path / "anywhere" / "created.db"
    path = _unsent(tmp_path, {stopped_job.agents[0].run_id: {"metrics": [_point()]}})
    path.write_text(json.dumps({**json.loads(path.read_text()), "tracking_uri": f"sqlite:///{nowhere}"}))
    with pytest.raises(ConfigError, match=r"created\.db' does not exist \(an import never creates one\)"):
        import_unsent(path)
    assert not nowhere.parent.exists()
    with pytest.raises(ConfigError, match=r"does not exist \(an import never creates one\)"):
        import_unsent(path, f"file://{tmp_path / 'no-such-store'}")
    assert not (tmp_path / "no-such-store").exists()


def test_an_import_into_a_silent_server_stops_with_the_trainings_timeout(tmp_path, stopped_job, monkeypatch):
    import socket
    import time

    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(8)  # connections are taken into the backlog and never answered
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_TIMEOUT", "2")
    path = _unsent(tmp_path, {stopped_job.agents[0].run_id: {"metrics": [_point()]}})
    before = _store_state(tmp_path)
    started = time.monotonic()
    try:
        with pytest.raises(ConfigError, match=r"cannot be reached \(reading the runs to import"):
            import_unsent(path, f"http://127.0.0.1:{silent.getsockname()[1]}")
    finally:
        silent.close()
    assert time.monotonic() - started < 30
    assert _store_state(tmp_path) == before and path.is_file()


def test_an_unsent_file_of_the_jobs_killed_runs_imports_once(tmp_path, stopped_job):
    a, b = (agent.run_id for agent in stopped_job.agents)
    path = _unsent(
        tmp_path, {a: {"metrics": [_point()], "tags": {"status_reason": "stopped"}}, b: {"status": "FAILED"}}
    )
    assert import_unsent(path) == 1
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    assert client.get_run(a).data.tags["status_reason"] == "stopped"
    assert max(m.step for m in client.get_metric_history(a, "episode/return")) == 10_000
    assert client.get_run(b).info.status == "FAILED"
    assert not path.exists() and path.with_name("unsent.json.imported").is_file()  # kept, renamed


def test_a_damaged_checkpoint_json_is_named(tmp_path, stopped_job):
    (tmp_path / "job" / "checkpoint.json").write_text('{"config": {"trunc')
    with pytest.raises(ConfigError, match=r"checkpoint\.json' is not readable JSON .*delete it"):
        _run(tmp_path, f"resume={tmp_path / 'job' / 'checkpoint.pt'}")
    assert {r.info.status for r in _runs(tmp_path, stopped_job)} == {"KILLED"}


def test_a_link_planted_in_a_resumed_folder_is_refused_not_followed(tmp_path, stopped_job):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (tmp_path / "job" / "seed1").symlink_to(elsewhere)  # the job would write seed1's files through it
    with pytest.raises(ConfigError, match=r"seed1' is a link or a file, not the job's own folder"):
        _run(tmp_path, f"resume={tmp_path / 'job' / 'checkpoint.pt'}")
    assert not list(elsewhere.iterdir())
    assert {r.info.status for r in _runs(tmp_path, stopped_job)} == {"KILLED"}


class _Planted:
    """A pickle whose loading writes a file: what torch.load(weights_only=False) of a crafted file runs."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (self.marker, "the pickle's code ran"))


@pytest.mark.parametrize(
    "target",
    [
        [
            "reward_clip._target_=dqnrepro.checkpoint.shutil.copyfile",
            "+reward_clip.src=SOURCE",
            "+reward_clip.dst=STOLEN",
        ],
        [
            "reward_clip._target_=dqnrepro.checkpoint.torch.load",
            "+reward_clip.f=EVIL",
            "+reward_clip.weights_only=false",
        ],
        ["reward_clip._target_=dqnrepro.train.os.system", "+reward_clip.command=touch STOLEN"],
        # the same kind through paths nobody listed: a module's imported name, a nested keyword argument
        [
            "reward_clip._target_=dqnrepro.envs.specs.np.save",
            "+reward_clip.file=STOLEN",
            "+reward_clip.arr=[1]",
        ],
        ["network._target_=dqnrepro.networks.torsos.torch.save", "+network.obj=1", "+network.f=STOLEN"],
        [
            "+env.kwargs.inner._target_=dqnrepro.checkpoint.shutil.copyfile",
            "+env.kwargs.inner.src=SOURCE",
            "+env.kwargs.inner.dst=STOLEN",
        ],
    ],
    ids=["copyfile", "torch-load", "os-system", "np-save", "torch-save", "nested"],
)
def test_a_target_names_a_registered_component_at_every_depth(tmp_path, target):
    source, stolen, evil, marker = (tmp_path / n for n in ("source.txt", "stolen", "evil.pt", "ran.txt"))
    source.write_text("anything readable")
    torch.save(_Planted(marker), evil)
    names = {"SOURCE": str(source), "STOLEN": str(stolen), "EVIL": str(evil)}
    overrides = [*JOB, f"tracking_uri=sqlite:///{tmp_path / 'mlflow.db'}", f"output_dir={tmp_path / 'out'}"]
    for item in target:
        for name, value in names.items():
            item = item.replace(name, value)
        overrides.append(item)
    key = target[0].split("=")[0].lstrip("+")
    with pytest.raises(ConfigError, match=rf"{key} \('[^']+'\) is not a registered .*component"):
        run_training(compose_config(overrides), overrides)
    assert not stolen.exists() and not marker.exists()
    assert not (tmp_path / "out").exists() and not (tmp_path / "mlflow.db").exists()


def test_a_helper_of_a_component_module_imports_nothing(tmp_path, monkeypatch):
    """``_require_package`` imports the module it is given: a function of dqnrepro.envs, not a component."""
    marker = tmp_path / "imported"
    (tmp_path / "planted_module.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    nested = "+env.kwargs.x"
    planted = [f"{nested}._target_=dqnrepro.envs._require_package", f"{nested}.module=planted_module"]
    planted += [f"{nested}.extra=none", f"{nested}.env_id=none"]
    with pytest.raises(
        ConfigError,
        match=r"env\.kwargs\.x\._target_ \('dqnrepro\.envs\._require_package'\) is not a registered",
    ):
        _run(tmp_path, *planted, out=tmp_path / "out")
    assert not marker.exists() and not (tmp_path / "out").exists() and not (tmp_path / "mlflow.db").exists()


def test_a_component_is_named_by_its_registered_name_only(tmp_path):
    # torch's Adam through dqnrepro.learners' import of torch is Adam, but not a name the registry holds:
    # a config names components, never import paths
    spelled = [*JOB, "optimizer._target_=dqnrepro.learners.torch.optim.Adam", "num_seeds=1"]
    with pytest.raises(ConfigError, match=r"optimizer\._target_ .* is not a registered optimizer component"):
        _run(tmp_path, *spelled[len(JOB) :], out=tmp_path / "refused")
    assert not (tmp_path / "refused").exists()
    named = [*JOB, "optimizer._target_=torch.optim.Adam", "num_seeds=1"]
    result = _run(tmp_path, *named[len(JOB) :], out=tmp_path / "job")
    assert len(result.agents) == 1


def test_a_preset_from_another_config_dir_is_judged_alike(tmp_path):
    import subprocess
    import sys

    from conftest import subprocess_env

    presets = tmp_path / "extra" / "experiment"
    presets.mkdir(parents=True)
    source, stolen = tmp_path / "source.txt", tmp_path / "stolen"
    source.write_text("anything readable")
    (presets / "evil.yaml").write_text(
        "# @package _global_\n"
        f"env:\n  kwargs:\n    inner:\n      _target_: dqnrepro.checkpoint.shutil.copyfile\n"
        f"      src: {source}\n      dst: {stolen}\n"
    )
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "dqnrepro.train",
            "--config-dir",
            str(tmp_path / "extra"),
            "+experiment=evil",
            f"output_dir={tmp_path / 'out'}",
            f"tracking_uri=sqlite:///{tmp_path / 'mlflow.db'}",
            f"hydra.run.dir={tmp_path / 'hydra'}",
            "logging.progress=false",
        ],
        capture_output=True,
        text=True,
        env=subprocess_env(),
        cwd=tmp_path,
    )
    assert done.returncode == 2, done.stderr[-2000:]
    assert (
        "env.kwargs.inner._target_ ('dqnrepro.checkpoint.shutil.copyfile') is not a registered component"
        in done.stderr
    )
    assert not stolen.exists() and not (tmp_path / "out").exists() and not (tmp_path / "mlflow.db").exists()


def test_one_job_per_folder_while_it_runs_and_a_killed_jobs_folder_resumes(tmp_path, capsys):
    import signal
    import time

    from test_refill import _finish, _train, _wait_for_glob  # the real processes and signals

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    args = [*JOB, "budget.env_steps=200000", "num_seeds=2", f"tracking_uri={uri}", "logging.progress=false"]
    folder = tmp_path / "job"
    running = _train([*args, f"output_dir={folder}"], tmp_path)
    try:
        _wait_for_glob(folder, "checkpoint.json", running)
        client = MlflowClient(uri)
        [experiment] = [e for e in client.search_experiments() if e.name == "cartpole_corrected"]
        before = {r.info.run_id: r.data.tags for r in client.search_runs([experiment.experiment_id])}
        resume = [*args, f"resume={folder / 'checkpoint.pt'}"]
        with pytest.raises(ConfigError, match=r"is in use: a job is running in its folder now"):
            run_training(compose_config(resume), resume)
        auto = [*args, "resume=auto", f"output_dir={folder}"]  # passes over the folder, naming it, and
        with pytest.raises(ConfigError, match=r"output_dir: .* is in use"):  # starts nothing in it
            run_training(compose_config(auto), auto)
        assert (
            f"resume=auto passes over {folder / 'checkpoint.pt'}: a job is running" in capsys.readouterr().err
        )
        copy = tmp_path / "copy"  # a copy of the folder is another folder, but the same runs
        shutil.copytree(folder, copy)
        from_copy = [*args, f"resume={copy / 'checkpoint.pt'}"]
        with pytest.raises(ConfigError, match=r"run \w+ \(seed 0\) is being trained by another job now"):
            run_training(compose_config(from_copy), from_copy)
        after = {r.info.run_id: r.data.tags for r in client.search_runs([experiment.experiment_id])}
        assert after.keys() == before.keys()  # no run started, none reopened or retagged
        assert all("resumed_at_env_step" not in tags for tags in after.values())
    finally:
        running.send_signal(signal.SIGKILL)
        _finish(running, expect=-signal.SIGKILL)
    # the kernel dropped the killed job's lock with its process: its folder resumes (the same config, so
    # the same budget: stopped by SIGTERM once it has written a checkpoint of its own)
    written = (folder / "checkpoint.json").stat().st_mtime_ns
    again = _train([*args, f"resume={folder / 'checkpoint.pt'}"], tmp_path)
    while (folder / "checkpoint.json").stat().st_mtime_ns == written:
        assert again.poll() is None, again.communicate()[0][-3000:]
        time.sleep(0.02)
    again.send_signal(signal.SIGTERM)
    assert "dqnrepro: resumed" in _finish(again, expect=128 + signal.SIGTERM)


def test_a_run_id_swapped_into_a_checkpoint_is_refused_and_that_run_untouched(tmp_path, stopped_job):
    third = _run(tmp_path, "study=third", out=tmp_path / "third")  # another job's FINISHED run
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    victim = third.agents[0].run_id
    before = client.get_run(victim)
    artifacts = sorted(a.path for a in client.list_artifacts(victim))
    path = tmp_path / "job" / "checkpoint.pt"
    payload = load_checkpoint(path)
    payload["run_ids"][0] = victim
    torch.save(payload, path)
    with pytest.raises(
        ConfigError, match=rf"run {victim} is not agent 0 of study .*\(its own tags say study 'third'"
    ):
        _run(tmp_path, f"resume={path}")
    after = client.get_run(victim)
    assert after.info.status == "FINISHED" and after.data.tags == before.data.tags
    assert after.data.metrics == before.data.metrics
    assert sorted(a.path for a in client.list_artifacts(victim)) == artifacts
    for run in _runs(tmp_path, stopped_job):  # nor were the job's own runs reopened
        assert run.info.status == "KILLED" and "resumed_at_env_step" not in run.data.tags


def test_another_applications_sqlite_database_is_refused_untouched(tmp_path):
    import sqlite3

    db = tmp_path / "app.db"
    with sqlite3.connect(db) as con:
        con.execute("CREATE TABLE patients (id INTEGER, name TEXT)")
        con.execute("INSERT INTO patients VALUES (1, 'x')")
    before = db.read_bytes()
    overrides = [
        *JOB,
        f"tracking_uri=sqlite:///{db}",
        f"output_dir={tmp_path / 'out'}",
        "logging.progress=false",
    ]
    with pytest.raises(
        ConfigError, match=r"is an SQLite database of something else \(its tables: patients\)"
    ):
        run_training(compose_config(overrides), overrides)
    assert db.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["app.db"]


def test_a_stores_password_is_never_logged_saved_or_printed(tmp_path, mlflow_server):
    from dqnrepro.train import report

    host = mlflow_server.split("://", 1)[1]
    uri = f"http://someone:s3cret-word@{host}"
    overrides = [
        *JOB,
        "num_seeds=1",
        f"tracking_uri={uri}",
        f"output_dir={tmp_path / 'out'}",
        "logging.progress=false",
    ]
    result = run_training(compose_config(overrides), overrides)
    assert "s3cret" not in report(result) and result.tracking_uri == mlflow_server
    run = MlflowClient(mlflow_server).get_run(result.agents[0].run_id)
    logged = json.dumps([run.data.params, run.data.tags])
    assert "s3cret" not in logged and f"tracking_uri={mlflow_server}" in run.data.tags["overrides"]
    for path in (tmp_path / "out").rglob("*"):  # config.yaml, overrides.yaml, checkpoints, episodes
        if path.is_file():
            assert b"s3cret" not in path.read_bytes(), path


def _cli(tmp_path: Path, *args: str):
    import subprocess
    import sys

    from conftest import subprocess_env

    flags = [a for a in args if a.startswith("-")]  # Hydra's flags (-m) before the overrides
    overrides = [
        "+experiment=cartpole_corrected",
        "logging.progress=false",
        *(a for a in args if a not in flags),
    ]
    command = [sys.executable, "-m", "dqnrepro.train", *flags, *overrides]
    return subprocess.run(command, capture_output=True, text=True, env=subprocess_env(), cwd=tmp_path)


def _finished_looking_job(folder: Path) -> dict[Path, bytes]:
    (folder / ".hydra").mkdir(parents=True)
    files = {
        folder / n: n.encode() for n in ("config.yaml", "checkpoint.json", ".hydra/config.yaml", "train.log")
    }
    for path, content in files.items():
        path.write_bytes(content)
    return files


@pytest.mark.parametrize(
    "case",
    ["job-folder", "planted-links", "interpolation", "long-name", "multirun-name", "chdir", "ftp-store"],
)
def test_what_hydra_would_write_is_judged_before_it_writes(tmp_path, case):
    victim, job = tmp_path / "victim.txt", tmp_path / "job"
    kept: dict[Path, bytes] = {}
    if case == "job-folder":  # another job's folder: Hydra would rewrite its .hydra/ and log
        kept = _finished_looking_job(job)
        done, message = _cli(tmp_path, f"hydra.run.dir={job}"), "is another job's folder (it holds"
    elif case == "planted-links":  # links where Hydra writes: it would write through them
        (job / ".hydra").mkdir(parents=True)
        (job / "train.log").symlink_to(victim)
        (job / ".hydra" / "config.yaml").symlink_to(victim)
        done, message = _cli(tmp_path, f"hydra.run.dir={job}"), "holds links where Hydra writes"
    elif case == "interpolation":
        done, message = (
            _cli(tmp_path, "study=${no_such_key}"),
            "study: Interpolation key 'no_such_key' not found",
        )
    elif case == "long-name":
        done, message = _cli(tmp_path, "experiment_name=" + "x" * 300), "must be an MLflow experiment name"
    elif case == "multirun-name":  # a multirun: refused before its store and parent run exist
        done, message = _cli(tmp_path, "-m", "study=../../etc", "seed=0,1"), "study ('../../etc') must be"
    elif case == "chdir":  # each job would put a store of its own in its folder
        done, message = (
            _cli(tmp_path, "hydra.job.chdir=true"),
            "hydra.job.chdir (true): a job would run inside",
        )
    else:  # not a store at all, named so, its password not echoed
        done = _cli(tmp_path, "tracking_uri=ftp://someone:s3cret@127.0.0.1/x")
        message = "tracking_uri ('ftp://127.0.0.1/x'): ftp:// is not a store MLflow can keep runs in"
        assert "s3cret" not in done.stderr
    assert done.returncode == 2, done.stderr[-2000:]
    assert "dqnrepro: configuration error: " in done.stderr and message in done.stderr, done.stderr[-2000:]
    assert "Traceback" not in done.stderr
    assert not victim.exists() and all(path.read_bytes() == content for path, content in kept.items())
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == (["job"] if job.exists() else []), left  # no outputs/, multirun/ or mlflow.db


@pytest.mark.parametrize("version", ["v1", "v2"])
def test_a_cgroup_memory_limit_of_either_version_bounds_the_memory_available(tmp_path, version):
    from dqnrepro.memory import _meminfo_available, available_bytes

    gib = 2**30
    v1 = ("memory/memory.limit_in_bytes", "memory/memory.usage_in_bytes")
    limit, usage = v1 if version == "v1" else ("memory.max", "memory.current")
    (tmp_path / limit).parent.mkdir(parents=True, exist_ok=True)
    (tmp_path / limit).write_text(f"{3 * gib // 2}\n")  # 1.5 GiB, the review's limit
    (tmp_path / usage).write_text(f"{gib // 4}\n")
    have = available_bytes(torch.device("cpu"), tmp_path)
    assert have == min(_meminfo_available(), 3 * gib // 2 - gib // 4)
    # "no limit": v1 writes a huge number, v2 "max"
    (tmp_path / limit).write_text("9223372036854771712\n" if version == "v1" else "max\n")
    assert available_bytes(torch.device("cpu"), tmp_path) == _meminfo_available()


def test_a_database_store_without_its_driver_is_named_so_without_its_password(tmp_path):
    if importlib.util.find_spec("psycopg2") is not None:
        pytest.skip("psycopg2 is installed here")
    overrides = [
        *JOB,
        "tracking_uri=postgresql://someone:s3cret@127.0.0.1/runs",
        f"output_dir={tmp_path / 'out'}",
    ]
    with pytest.raises(
        ConfigError, match=r"postgresql:// needs its database driver, the Python module 'psycopg2'"
    ) as err:
        run_training(compose_config(overrides), overrides)
    assert "s3cret" not in str(err.value) and not (tmp_path / "out").exists()


@pytest.mark.parametrize("root", ["/", "HOME"])
def test_resume_auto_never_walks_the_whole_filesystem(tmp_path, root):
    import subprocess
    import sys

    from conftest import subprocess_env

    base = str(Path.home()) if root == "HOME" else ""
    before = sorted(os.listdir(Path(base or "/")))
    done = subprocess.run(
        [sys.executable, "-m", "dqnrepro.train", "+experiment=cartpole", "smoke=true", "resume=auto",
         f"hydra.run.dir={base}/dqnrepro-test-" + "${now:%Y-%m-%d_%H-%M-%S-%f}"],
        cwd=tmp_path, env=subprocess_env(), capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 2 and "resume=auto would search all of" in done.stderr, done.stderr[-1500:]
    assert sorted(os.listdir(Path(base or "/"))) == before and list(tmp_path.iterdir()) == []
