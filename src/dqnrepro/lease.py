"""A run's owner, recorded in the run itself: one live job per MLflow run, whatever the store's spelling,
the job's folder, ``TMPDIR`` or HOME, and across machines that share a tracking server.

    Owner.this_process()          who this job is: a job id, its host, its pid (and when that pid started)
    lease_tag(owner, claimed, hb)  the tag a job writes on each run it trains: key LEASE_PREFIX + job id
    leases_of(tags)                the leases a run's tags hold
    Lease.alive(now)               None while its job may still write; else why it expired
    winner(leases)                 the one live lease that owns the run (the deterministic tie-break)
    LeaseLost                      raised by the flush of a job that lost its runs

MLflow's tags have no compare-and-set, so each job writes a tag of its own (its key names the job, so
two jobs never overwrite each other's), waits a short settle, and reads the run's tags back. Of the
live leases it then sees, the earliest claim wins, ties broken by the smaller job id: every job that
reads the same tags picks the same winner, and a loser removes its own tag and is refused naming the
winner. A job whose write lands after another's read-back claimed later (clocks agreeing to well
within the settle), so it loses to it.

A lease expires when its job is gone: at once on its own host (its pid is not running, or is another
process that reused the number: the start time recorded differs; or the host has rebooted), and
elsewhere ``LEASE_TTL_S`` after its last heartbeat. The heartbeat is renewed at the job's flushes; while
the store is away nothing can be renewed, so a job whose outage outlasts the TTL may find its runs
taken over by a job resumed on another host: it checks its lease before it flushes anything and, if
it lost it, writes nothing more to those runs (the other job resumed from a checkpoint and logs those
steps itself).
"""

from __future__ import annotations

import json
import os
import socket
import time
import uuid
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

from dqnrepro.errors import ConfigError

LEASE_PREFIX = "dqnrepro.lease."
LEASE_TTL_S = (
    900.0  # a remote job's silence after which its lease is free (a long evaluation flushes nothing)
)
HEARTBEAT_S = 60.0  # how often a job renews its leases (at a flush)
SETTLE_S = 0.3  # the wait between writing a lease and reading the run back (raised to twice the write's time)


class LeaseLost(ConfigError):
    """This job's runs were taken over by another job: it writes nothing more to them."""


def _read(path: str) -> str:
    try:
        return Path(path).read_text().strip()
    except OSError:
        return ""


def host_identity() -> str:
    """This machine, as a lease names it: host name and machine id (two containers of one kernel that
    share a host name still differ in their machine ids)."""
    machine = _read("/etc/machine-id") or _read("/var/lib/dbus/machine-id")
    return f"{socket.gethostname()}/{machine[:12]}" if machine else socket.gethostname()


def process_start(pid: int) -> str:
    """When ``pid`` started (clock ticks since boot, from /proc), "" where that cannot be read: a pid
    reused by a later process has another start."""
    stat = _read(f"/proc/{pid}/stat")
    fields = stat.rpartition(")")[2].split()  # the command name in parentheses may hold spaces
    return fields[19] if len(fields) > 19 else ""


@dataclass(frozen=True)
class Owner:
    """The job a lease names."""

    job_id: str
    host: str
    boot: str  # the kernel's boot id: a pid of an earlier boot is no longer running
    pid: int
    pid_start: str

    @classmethod
    def this_process(cls) -> Owner:
        pid = os.getpid()
        boot = _read("/proc/sys/kernel/random/boot_id")
        return cls(uuid.uuid4().hex[:16], host_identity(), boot, pid, process_start(pid))

    def describe(self) -> str:
        return f"job {self.job_id} (pid {self.pid} on {self.host})"


@dataclass(frozen=True)
class Lease:
    owner: Owner
    claimed: float  # when the job took the run (seconds since the epoch, its host's clock)
    heartbeat: float  # when it last said it is alive

    def alive(self, now: float | None = None) -> str | None:
        """None while the lease's job may still be writing; otherwise why it is gone."""
        o = self.owner
        if o.host == host_identity():
            if o.boot and o.boot != _read("/proc/sys/kernel/random/boot_id"):
                return "its host has restarted since"
            if not _pid_running(o.pid):
                return f"pid {o.pid} is not running"
            if o.pid_start and process_start(o.pid) not in ("", o.pid_start):
                return f"pid {o.pid} is another process now"
            return None
        silent = (time.time() if now is None else now) - self.heartbeat
        return f"silent for {silent:.0f} s" if silent > LEASE_TTL_S else None

    def describe(self, now: float | None = None) -> str:
        silent = (time.time() if now is None else now) - self.heartbeat
        return f"{self.owner.describe()}, last heartbeat {max(silent, 0):.0f} s ago"


def _pid_running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def lease_tag(owner: Owner, claimed: float, heartbeat: float) -> tuple[str, str]:
    value = {**asdict(owner), "claimed": round(claimed, 3), "heartbeat": round(heartbeat, 3)}
    return LEASE_PREFIX + owner.job_id, json.dumps(value, separators=(",", ":"))


def leases_of(tags: Mapping[str, str]) -> list[Lease]:
    """The leases among a run's tags (a malformed one, which no job wrote, is not a lease)."""
    found = []
    for key, value in tags.items():
        if not key.startswith(LEASE_PREFIX):
            continue
        try:
            d = json.loads(value)
            owner = Owner(
                str(d["job_id"]), str(d["host"]), str(d["boot"]), int(d["pid"]), str(d["pid_start"])
            )
            lease = Lease(owner, float(d["claimed"]), float(d["heartbeat"]))
        except (ValueError, TypeError, KeyError):
            continue
        if key == LEASE_PREFIX + owner.job_id:
            found.append(lease)
    return found


def winner(leases: Iterable[Lease]) -> Lease | None:
    """The live lease that owns the run: the earliest claim, then the smaller job id."""
    live = [lease for lease in leases if lease.alive() is None]
    return min(live, key=lambda lease: (lease.claimed, lease.owner.job_id), default=None)
