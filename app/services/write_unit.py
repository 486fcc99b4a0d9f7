"""One unit of work for every change to an asset, durably and exactly once (SPEC §5; docs/sessions.md).

A change is a batch of readings (app.services.ingest), a retraction or correction
(app.services.corrections), a replay (app.services.replay), load records (app.services.loads),
a renewal (app.services.life_records) or a rebinding (app.services.reconfiguration). Whatever the
change, the unit runs it the same way, under the asset's in-process lock:

1. *start* — the asset's version: from this process's cached sessions when the change may
   start from them without reading (the usual stream), else read (one indexed row), with the
   sessions at that version when the change needs them (app.services.session_store);
2. *apply* — the change reads what it needs and works in memory, yielding each record it applies
   (:class:`~app.services.participants.Step`), which the unit reports to the participants: the
   history, the alert evaluation with its events and webhook outbox rows
   (app.services.participants). The change never calls back into the unit;
3. *commit* — one transaction: the version bumped only if it is still the one the change
   started at, the change's log rows, the participants' rows, and the snapshots the change must
   store with them (app.db.asset_writes): a change that rewrites a component's log before its
   head stores that component's rebuilt snapshot, and under ``SESSION_WRITE_MODE=snapshot``
   every change stores its touched snapshots; under ``log`` (the default) records are committed
   without them;
4. *after* — the cache, the participants (open alerts cached, events counted, the delivery
   thread woken) and the snapshotter (app.services.snapshots).

A change that fails anywhere stores nothing and drops what it changed in memory. A writer in
another process that committed first makes the version check fail; the change is then computed
again from what that writer stored. After two such losses the next try is *exclusive*: it holds
the write turn (SQLite) or a row lock on the asset (``SELECT … FOR UPDATE``, other databases)
from its read to its commit, so it cannot lose again and no change starves.
"""

from __future__ import annotations

import logging
from collections.abc import Generator, Mapping
from contextlib import closing, nullcontext
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, Protocol

from sqlalchemy.engine import Connection, Engine

from app.db import asset_reads
from app.db.asset_writes import AssetWrites, Check, ComponentSnapshot, Write, snapshot_rows, store
from app.db.session import write_turn
from app.estimation import Estimator
from app.observability import DEGENERATE_UPDATES
from app.services import alert_rules, session_store, snapshots
from app.services.alert_deriver import Deriver
from app.services.alert_evaluator import AlertParticipant
from app.services.errors import Conflict, asset_not_found
from app.services.locks import ASSET_LOCKS, COMPUTE_TURN
from app.services.participants import History, Participant, Step
from app.services.rebuild import snapshot_of

MAX_ATTEMPTS = 8
#: Attempts that read without locking; later ones lock the asset from the read to the commit.
OPTIMISTIC_ATTEMPTS = 2
logger = logging.getLogger("app.services.write_unit")


@dataclass
class Applied:
    """What a change made of the asset in memory, for the unit to commit."""

    #: what the caller of the change gets back
    result: Any
    #: the change's log rows (records appended or changed) and its own rows (an audit record)
    log: list[Write] = field(default_factory=list)
    #: component → the records it appended (seq, received_at), for a change that appends
    appended: dict[str, list[tuple[int, datetime]]] = field(default_factory=dict)
    #: the rebuilt sessions of a change that rewrote their logs before the head (stored with it)
    rebuilt: dict[str, Estimator] = field(default_factory=dict)
    #: the asset's count of retracted measurements after the change
    retracted: int = 0
    #: the asset's last record after the change
    head: int = 0

    @property
    def writes(self) -> bool:
        return bool(self.log or self.appended or self.rebuilt)


@dataclass(frozen=True)
class Start:
    """What one attempt at a change starts from (plain data: a change reads it, never calls the unit)."""

    engine: Engine
    #: the attempt's read transaction; None when it started from the cache (a change that must read
    #: never does: it says so with ``reads_sessions`` False or :meth:`Change.from_cache`)
    conn: Connection | None
    tenant: str
    asset_id: str
    version: int
    retracted: int
    #: the asset's sessions at ``version`` (empty for a change that builds its own)
    sessions: dict[str, Estimator]


class Change(Protocol):
    """One kind of change to an asset. The unit calls, for every attempt, :meth:`prepare`, then
    iterates :meth:`steps`, then takes :meth:`applied`; after the commit, :meth:`committed`."""

    #: whether the change works on the asset's current sessions (else it builds its own)
    reads_sessions: bool

    def from_cache(self, sessions: dict[str, Estimator]) -> bool:
        """Whether the change may start from this process's cached ``sessions`` without reading."""
        ...

    def prepare(self, start: Start) -> Mapping[str, int] | None:
        """Read what the change needs and check it (raising its refusals); None for a change that appends
        records, else component → the first record it rebuilds (its history and events are derived again
        from there)."""
        ...

    def steps(self, start: Start) -> Generator[Step, None, None]:
        """Apply the change in memory: one :class:`Step` per record applied (and reported to the
        participants), each yielded inside that record's compute turn (app.services.locks)."""
        ...

    def applied(self, start: Start) -> Applied: ...

    def committed(self, result: Any) -> None: ...


def participants_of(start: Start, rebuild_from: Mapping[str, int] | None) -> list[Participant]:
    """The participants of a change that appends records (``rebuild_from`` None), or of a rebuild of
    each component of ``rebuild_from`` from its record on."""
    if rebuild_from is None:
        return [History(start.asset_id), AlertParticipant.open(start.engine, start.conn, start.tenant,
                                                               start.asset_id, start.version, start.sessions)]
    conn = start.conn
    if conn is None:
        raise RuntimeError("a rebuild reads the asset: it never starts from the cache")
    fleets = alert_rules.component_fleets(conn, start.asset_id)
    return [History(start.asset_id, dict(rebuild_from)),
            Deriver.open(conn, start.tenant, start.asset_id, fleets, rebuild_from)]


def report(asset_id: str, step: Step, participants: list[Participant]) -> None:
    """One applied record, to every participant (in its compute turn)."""
    if step.state["degenerate"]:
        note_degenerate(asset_id, step.component, step.cycles)
    for participant in participants:
        participant.observe(step)


def note_degenerate(asset_id: str, component: str, cycles: float) -> None:
    """Log and count an update that left a cloud degenerate (the engine has rejuvenated it)."""
    DEGENERATE_UPDATES.inc()
    logger.warning("degenerate update: asset %s component %s at cycles %g; the cloud was rejuvenated",
                   asset_id, component, cycles)


def run(engine: Engine, tenant: str, asset_id: str, change: Change) -> Any:
    """Run ``change`` on the asset to its commit; its result. Raises the change's errors (nothing is
    stored then), NotFound for an asset the tenant does not have, or Conflict when other writers
    kept winning."""
    with ASSET_LOCKS.hold(asset_id):
        for attempt in range(MAX_ATTEMPTS):
            done, result = _attempt(engine, tenant, asset_id, change, exclusive=attempt >= OPTIMISTIC_ATTEMPTS)
            if done:
                return result
    raise Conflict(f"asset {asset_id!r} is being updated by other writers; retry the request")


def _attempt(engine: Engine, tenant: str, asset_id: str, change: Change, exclusive: bool) -> tuple[bool, Any]:
    """One try: (True, result), or (False, None) when another process wrote the asset first.

    An optimistic try hands its write to the group committer, whose version check fails if
    another process got there first; it starts from the cached sessions when the change allows.
    An ``exclusive`` try holds the SQLite write turn, or a row lock on the asset elsewhere, from
    its read to its own commit.
    """
    cached = None if exclusive else session_store.session_cache().latest(asset_id, tenant)
    if cached is not None and change.reads_sessions and change.from_cache(cached[1]):
        version, sessions, retracted = cached
        return _complete(Start(engine, None, tenant, asset_id, version, retracted, sessions), change, exclusive)
    with engine.connect() as conn, (write_turn(engine) if exclusive else nullcontext()):
        if change.reads_sessions:
            version, sessions, retracted = session_store.load(conn, tenant, asset_id, lock_row=exclusive)
            start = Start(engine, conn, tenant, asset_id, version, retracted, sessions)
        else:
            head = asset_reads.head(conn, asset_id, lock_row=exclusive)
            if head is None or head.tenant != tenant:
                raise asset_not_found(asset_id)
            start = Start(engine, conn, tenant, asset_id, int(head.version), int(head.retracted_measurements), {})
        return _complete(start, change, exclusive)


def _complete(start: Start, change: Change, exclusive: bool) -> tuple[bool, Any]:
    """Apply ``change`` from ``start``, commit it and do what follows; (False, None) if the write lost."""
    participants: list[Participant] = []
    try:
        participants = participants_of(start, change.prepare(start))
        with closing(change.steps(start)) as steps:  # a step yielded in a compute turn: never left holding it
            for step in steps:
                report(start.asset_id, step, participants)
        applied = change.applied(start)
        if not applied.writes:
            if start.conn is not None:
                start.conn.rollback()
            change.committed(applied.result)
            return True, applied.result
        dialect = start.engine.dialect
        stored = _snapshots(start, applied)
        checks: list[Check] = [check for p in participants for check in p.checks(dialect)]
        writes: list[Write] = [*applied.log, *(w for p in participants for w in p.writes(dialect))]
        writes += snapshot_rows(dialect, start.asset_id, stored) if stored else []
        plan = AssetWrites.prepare(dialect, start.asset_id, start.version, applied.retracted, writes, checks)
        if not store(start.engine, plan, start.conn, exclusive):
            _abandon(start, participants)
            return False, None
    except BaseException:
        if start.conn is not None:
            start.conn.rollback()
        _abandon(start, participants)
        raise
    _after(start, applied, bool(stored))
    for participant in participants:
        participant.committed(start.version + 1)
    change.committed(applied.result)
    return True, applied.result


def _after(start: Start, applied: Applied, stored: bool) -> None:
    """After the commit: the cache and the sessions' places in their logs, and the snapshotter."""
    cache = session_store.session_cache()
    if applied.rebuilt:
        cache.drop(start.asset_id)
        return
    sessions = start.sessions
    for cid, records in applied.appended.items():
        est = sessions[cid]
        if stored:
            session_store.place(est, applied.head, (), est.parameters_bytes())
        else:
            session_store.committed(est, records)
    cache.put(start.asset_id, start.version + 1, sessions, start.tenant, applied.retracted)
    if not stored:
        snapshots.SNAPSHOTTER.after_commit(start.engine, start.asset_id, sessions)


def _snapshots(start: Start, applied: Applied) -> list[ComponentSnapshot]:
    """The snapshots ``applied`` stores in its transaction (made in the compute turn): its rebuilt
    sessions, or (in snapshot mode) every session it appended to; none for appended records in log mode."""
    if applied.rebuilt:
        with COMPUTE_TURN:
            return [snapshot_of(cid, est, applied.head) for cid, est in applied.rebuilt.items()]
    if snapshots.log_mode():
        return []
    with COMPUTE_TURN:
        return [snapshot_of(cid, est, applied.head, session_store.parameters_stored(est))
                for cid, est in start.sessions.items() if cid in applied.appended]


def _abandon(start: Start, participants: list[Participant]) -> None:
    """After a lost or failed write: what the attempt changed in memory is dropped."""
    session_store.session_cache().drop(start.asset_id)
    alert_rules.forget(start.tenant, start.asset_id)
    for participant in participants:
        participant.abandoned()
