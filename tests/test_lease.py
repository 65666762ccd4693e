"""A run's owner recorded in the run (``dqnrepro.lease``): a job that trains a run holds a lease tag in it;
a second job finding a live lease is refused naming the other job, whatever machine, folder or store
spelling it comes from; a killed job's lease expires at once on its own host; of two jobs taking one run
at the same moment exactly one wins; a job that lost its runs writes nothing more to them."""

from __future__ import annotations

import json
import signal
import sqlite3
import threading
import time
from dataclasses import astuple
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient
from test_refill import _finish, _train, _wait_for_glob

from dqnrepro.errors import ConfigError
from dqnrepro.lease import LEASE_PREFIX, LEASE_TTL_S, Owner, lease_tag, leases_of, winner
from dqnrepro.tracking import Tracker

REMOTE = Owner("remote0001", "another-host/0123456789ab", "boot-of-another-host", 4242, "77")


def _store_counts(db: Path) -> tuple:
    with sqlite3.connect(db) as con:
        return tuple(
            con.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in ("metrics", "tags", "runs")
        )


def _leases(client: MlflowClient, run_id: str) -> dict[str, str]:
    return {k: v for k, v in client.get_run(run_id).data.tags.items() if k.startswith(LEASE_PREFIX)}


def test_a_live_lease_refuses_a_resume_and_a_killed_jobs_lease_expires_at_once(tmp_path):
    db = tmp_path / "mlflow.db"
    args = [
        "+experiment=cartpole_corrected",
        "budget.env_steps=30000",
        "budget.stop_when_solved=false",
        "checkpoint.every_env_steps=300",
        "eval.episodes=1",
        "logging.progress=false",
        f"tracking_uri=sqlite:///{db}",
    ]
    first = _train([*args, f"output_dir={tmp_path / 'job'}"], tmp_path)
    _wait_for_glob(tmp_path / "job", "checkpoint.pt", first)
    time.sleep(1.0)  # past its first flush
    first.kill()  # SIGKILL: no chance to release anything
    first.communicate(timeout=60)
    client = MlflowClient(tracking_uri=f"sqlite:///{db}")
    (run,) = client.search_runs(client.get_experiment_by_name("cartpole_corrected").experiment_id)
    run_id = run.info.run_id
    (killed,) = leases_of(_leases(client, run_id))
    assert killed.owner.pid == first.pid and killed.alive() == f"pid {first.pid} is not running"

    # a job on another machine holds the run now: refused, naming it, with the store left as it was
    now = time.time()
    client.set_tag(run_id, *lease_tag(REMOTE, now - 5, now))
    before = (_store_counts(db), client.get_run(run_id).info.status, _leases(client, run_id))
    refused = _train([*args, f"resume={tmp_path / 'job' / 'checkpoint.pt'}"], tmp_path)
    out = _finish(refused, expect=2)
    assert "is being trained by job remote0001 (pid 4242 on another-host/0123456789ab)" in out, out[-2000:]
    assert (_store_counts(db), client.get_run(run_id).info.status, _leases(client, run_id)) == before
    assert not (tmp_path / "outputs").exists()  # the refused job made no folder of its own

    # the remote job has been silent longer than the TTL, and the killed one is gone: resumed at once
    client.set_tag(run_id, *lease_tag(REMOTE, now - LEASE_TTL_S - 100, now - LEASE_TTL_S - 60))
    resumed = _train([*args, f"resume={tmp_path / 'job' / 'checkpoint.pt'}"], tmp_path)
    deadline = time.time() + 120
    while not (held := leases_of(_leases(client, run_id))) or held[0].owner.pid != resumed.pid:
        assert resumed.poll() is None and time.time() < deadline, resumed.communicate()[0][-2000:]
        time.sleep(0.2)
    assert held[0].owner.job_id not in (killed.owner.job_id, "remote0001")
    time.sleep(0.5)  # past the resume's settle: the expired leases are tidied away, its own alone
    assert len(leases_of(_leases(client, run_id))) == 1
    resumed.send_signal(signal.SIGTERM)
    _finish(resumed, expect=128 + signal.SIGTERM)
    assert _leases(client, run_id) == {}  # stopped with a checkpoint: released, resumable anywhere now
    assert client.get_run(run_id).info.status == "KILLED"
    assert "dqnrepro: resumed" in (tmp_path / "job" / "train.log").read_text()  # its log, in its folder
    assert not (tmp_path / "outputs").exists()


def _one_run(tmp_path: Path) -> tuple[str, str, MlflowClient]:
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    starter = Tracker(uri, "lease")
    (run_id,) = starter.start_runs([0], ["lease/seed0"], [{}], {}).values()
    starter.end_run(0, "KILLED")
    assert starter.close(tmp_path / "unsent.json") is None
    client = MlflowClient(tracking_uri=uri)
    assert _leases(client, run_id) == {}  # a job that ended hands its leases back
    return uri, run_id, client


def test_two_jobs_taking_one_run_at_once_one_wins_the_other_is_refused_naming_it(tmp_path):
    uri, run_id, client = _one_run(tmp_path)
    trackers = [Tracker(uri, "lease") for _ in range(2)]  # two jobs (one pid, both alive: both leases live)
    start = threading.Barrier(2)
    outcome: dict[int, str] = {}

    def take(i: int) -> None:
        start.wait()
        try:
            trackers[i].attach({0: run_id}, reopen=[0])
            outcome[i] = "won"
        except ConfigError as err:
            outcome[i] = str(err)
        except Exception as err:  # anything else is a failure of the test, said as such
            outcome[i] = f"unexpected {type(err).__name__}: {err}"

    threads = [threading.Thread(target=take, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert sorted(outcome) == [0, 1] and list(outcome.values()).count("won") == 1, outcome
    won = next(i for i, o in outcome.items() if o == "won")
    lost = 1 - won
    assert f"is being trained by job {trackers[won].owner.job_id}" in outcome[lost]
    (holder,) = leases_of(_leases(client, run_id))  # the loser's lease removed, the winner's kept
    assert holder.owner == trackers[won].owner and winner([holder]) == holder
    trackers[won].close(tmp_path / "unsent.json")


def test_a_job_whose_run_was_taken_over_writes_nothing_more_to_it(tmp_path):
    uri, run_id, client = _one_run(tmp_path)
    job = Tracker(uri, "lease", flush_every_s=0.0)
    job.attach({0: run_id}, reopen=[0])
    job.log_metrics(0, {"return": 1.0}, 1)
    assert job.flush()
    assert [m.step for m in client.get_metric_history(run_id, "return")] == [1]
    # its store was away past the TTL; a job on another host judged the lease expired and took the run
    client.delete_tag(run_id, lease_tag(job.owner, 0, 0)[0])
    client.set_tag(run_id, *lease_tag(REMOTE, time.time(), time.time()))
    job.log_metrics(0, {"return": 2.0}, 2)
    with pytest.raises(ConfigError, match="taken over by job remote0001"):
        job._lease_checked = 0.0  # a second after the last check (the check is at most once a second)
        job.flush()
    job.end_run(0, "FAILED", "anything")
    assert job.close(tmp_path / "unsent.json") is None
    assert [m.step for m in client.get_metric_history(run_id, "return")] == [1]  # nothing after the loss
    run = client.get_run(run_id)
    assert run.info.status == "RUNNING" and "status_reason" not in run.data.tags
    assert json.loads(_leases(client, run_id)[LEASE_PREFIX + "remote0001"])["pid"] == 4242


def test_lease_expiry_on_its_own_host_and_elsewhere():
    me = Owner.this_process()
    now = time.time()
    assert leases_of(dict([lease_tag(me, now, now)]))[0].alive() is None
    reused = Owner(me.job_id, me.host, me.boot, me.pid, "1")  # the pid number, another process's start
    assert leases_of(dict([lease_tag(reused, now, now)]))[0].alive() == f"pid {me.pid} is another process now"
    rebooted = Owner(me.job_id, me.host, "an-earlier-boot", me.pid, me.pid_start)
    assert leases_of(dict([lease_tag(rebooted, now, now)]))[0].alive() == "its host has restarted since"
    remote = leases_of(dict([lease_tag(REMOTE, now - 10, now - 5)]))[0]
    assert (
        remote.alive(now) is None and remote.alive(now + LEASE_TTL_S) == f"silent for {LEASE_TTL_S + 5:.0f} s"
    )
    forged = {LEASE_PREFIX + "someone": lease_tag(REMOTE, now, now)[1], LEASE_PREFIX + "x": "{not json"}
    assert leases_of(forged) == []  # a tag whose key is not its job's, or not a lease at all

    def lease(job_id: str, claimed: float):
        return leases_of(dict([lease_tag(Owner(job_id, *astuple(REMOTE)[1:]), claimed, now)]))[0]

    a, b, c = lease("aaaa", now - 1), lease("bbbb", now - 1), lease("0000", now)
    assert winner([b, c, a]) == a  # the earliest claim, then the smaller job id
