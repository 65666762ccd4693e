"""MLflow tracking: one run per agent, metrics buffered and written in batches, a store's outage waited
out while training goes on, what never got through saved to ``unsent.json`` and imported later.

    store.py       which store: the tracking URI resolved and spelled once, SQLite paths, the artifact root
    outage.py      a store that fails: a locked one waited for, an outage told from a bad request, each
                   error said with what to do
    opening.py     a store checked before MLflow opens it, the lock while its schema is built, prepare_store
    provenance.py  where and from what a run trained: machine_state, git_state
    writes.py      what a run is sent: parameters flattened within MLflow's limits, the deferred writes
    tracker.py     RunTracker (the loop's interface), Tracker (MLflow), NullTracker (nothing written)
    unsent.py      an unsent.json checked whole and imported into its store
    command.py     python -m dqnrepro.tracking: import, serve

What most callers use, importable from here (the rest from its module):

    Tracker, NullTracker, RunTracker    the tracker the loop writes through
    resolve_tracking_uri(config_uri)    the store a job writes to
    redact_overrides(overrides)         the command line as it may be logged
    where_to_look(uri, experiment_id)   the end of run's lines on the store
    prepare_store(uri)                  a store ready before several jobs open it at once
"""

from __future__ import annotations

from dqnrepro.tracking.opening import prepare_store
from dqnrepro.tracking.store import redact_overrides, resolve_tracking_uri, where_to_look
from dqnrepro.tracking.tracker import NullTracker, RunTracker, Tracker

__all__ = [
    "NullTracker",
    "RunTracker",
    "Tracker",
    "prepare_store",
    "redact_overrides",
    "resolve_tracking_uri",
    "where_to_look",
]
