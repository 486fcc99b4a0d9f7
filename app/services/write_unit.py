"""One unit of work for every change to an asset, durably and exactly once (SPEC §5; docs/sessions.md).

A change is a batch of readings (app.services.measurements), a retraction or correction
(app.services.corrections) or a replay (app.services.replay); load, renewal and
reconfiguration records are meant to be more of them. Whatever the change, the unit runs it the
same way, under the asset's in-process lock:

1. *start* — the asset's version: from this process's cached trackers when the change may
   start from them without reading (the usual stream), else read (one indexed row), with the
   trackers at that version when the change needs them (app.services.tracker_store);
2. *apply* — the change works in memory and reports each record it applies (:meth:`Unit.step`)
   to the participants: the history, the alert evaluation with its events and webhook outbox
   rows (app.services.participants);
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
from collections.abc import Mapping
from contextlib import nullcontext
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, Protocol

from sqlalchemy.engine import Connection, Engine

from app.db import asset_reads
from app.db.asset_writes import AssetWrites, Check, Write, snapshot_rows, store
from app.db.session import write_turn
from app.estimation import Estimator
from app.observability import DEGENERATE_UPDATES
from app.services import alert_rules, snapshots, tracker_store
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
    #: the rebuilt trackers of a change that rewrote their logs before the head (stored with it)
    rebuilt: dict[str, Estimator] = field(default_factory=dict)
    #: the asset's count of retracted measurements after the change
    retracted: int = 0
    #: the asset's last record after the change
    head: int = 0

    @property
    def writes(self) -> bool:
        return bool(self.log or self.appended or self.rebuilt)


class Change(Protocol):
    """One kind of change to an asset."""

    #: whether :meth:`apply` works on the asset's current trackers (else it builds its own)
    reads_trackers: bool

    def from_cache(self, trackers: dict[str, Estimator]) -> bool:
        """Whether the change may start from this process's cached ``trackers`` without reading."""
        ...

    def apply(self, unit: Unit) -> Applied: ...


class Unit:
    """One attempt at a change: what it started from, and the participants it reports to."""

    def __init__(self, engine: Engine, conn: Connection | None, tenant: str, asset_id: str, version: int,
                 retracted: int, trackers: dict[str, Estimator] | None) -> None:
        self.engine, self.conn, self.tenant, self.asset_id = engine, conn, tenant, asset_id
        self.version, self.retracted = version, retracted
        self._trackers = trackers
        self.participants: list[Participant] = []

    @property
    def trackers(self) -> dict[str, Estimator]:
        if self._trackers is None:
            raise RuntimeError("this change does not work on the asset's trackers")
        return self._trackers

    def read(self) -> Connection:
        """The connection of the attempt's read transaction (a change that must read has one)."""
        if self.conn is None:
            raise RuntimeError("the change started from the cache and cannot read")
        return self.conn

    def begin(self, rebuild_from: Mapping[str, int] | None = None) -> None:
        """Open the participants: of a change that appends records (``rebuild_from`` None), or of a rebuild
        of each component of ``rebuild_from`` from its record on (its history and events derived again)."""
        if rebuild_from is None:
            components = self._trackers or {}
            self.participants = [History(self.asset_id), AlertParticipant.open(
                self.engine, self.conn, self.tenant, self.asset_id, self.version, list(components))]
            return
        conn = self.read()
        fleets = alert_rules.component_fleets(conn, self.asset_id)
        self.participants = [History(self.asset_id, dict(rebuild_from)),
                             Deriver.open(conn, self.tenant, self.asset_id, fleets, rebuild_from)]

    def step(self, component: str, est: Estimator, treatment: str, seq: int, cycles: float,
             at: datetime) -> dict[str, Any]:
        """Report record ``seq`` just applied to ``component``'s tracker ``est``; its state after it.

        Called in the compute turn of the update (app.services.locks.COMPUTE_TURN).
        """
        state = est.state()
        if state["degenerate"]:
            note_degenerate(self.asset_id, component, cycles)
        step = Step(component, est, state, treatment, seq, cycles, at)
        for participant in self.participants:
            participant.observe(step)
        return state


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
    another process got there first; it starts from the cached trackers when the change allows.
    An ``exclusive`` try holds the SQLite write turn, or a row lock on the asset elsewhere, from
    its read to its own commit.
    """
    cached = None if exclusive else tracker_store.tracker_cache().latest(asset_id, tenant)
    if cached is not None and change.reads_trackers and change.from_cache(cached[1]):
        version, trackers, retracted = cached
        return _complete(Unit(engine, None, tenant, asset_id, version, retracted, trackers), change, exclusive)
    with engine.connect() as conn, (write_turn(engine) if exclusive else nullcontext()):
        if change.reads_trackers:
            version, trackers, retracted = tracker_store.load(conn, tenant, asset_id, lock_row=exclusive)
            unit = Unit(engine, conn, tenant, asset_id, version, retracted, trackers)
        else:
            head = asset_reads.head(conn, asset_id, lock_row=exclusive)
            if head is None or head.tenant != tenant:
                raise asset_not_found(asset_id)
            unit = Unit(engine, conn, tenant, asset_id, int(head.version), int(head.retracted_measurements), None)
        return _complete(unit, change, exclusive)


def _complete(unit: Unit, change: Change, exclusive: bool) -> tuple[bool, Any]:
    """Apply ``change`` in ``unit``, commit it and do what follows; (False, None) if the write lost."""
    cache = tracker_store.tracker_cache()
    try:
        applied = change.apply(unit)
        if not applied.writes:
            if unit.conn is not None:
                unit.conn.rollback()
            return True, applied.result
        dialect = unit.engine.dialect
        with COMPUTE_TURN:
            stored = _snapshots(unit, applied)
        checks: list[Check] = [check for p in unit.participants for check in p.checks(dialect)]
        writes: list[Write] = [*applied.log, *(w for p in unit.participants for w in p.writes(dialect))]
        writes += snapshot_rows(dialect, unit.asset_id, stored) if stored else []
        plan = AssetWrites.prepare(dialect, unit.asset_id, unit.version, applied.retracted, writes, checks)
        if not store(unit.engine, plan, unit.conn, exclusive):
            _abandon(unit)
            return False, None
    except BaseException:
        if unit.conn is not None:
            unit.conn.rollback()
        _abandon(unit)
        raise
    version = unit.version + 1
    if applied.rebuilt:
        cache.drop(unit.asset_id)
    else:
        trackers = unit.trackers
        for cid, records in applied.appended.items():
            est = trackers[cid]
            if stored:
                tracker_store.place(est, applied.head, (), est.parameters_bytes())
            else:
                tracker_store.committed(est, records)
        cache.put(unit.asset_id, version, trackers, unit.tenant, applied.retracted)
        if not stored:
            snapshots.SNAPSHOTTER.after_commit(unit.engine, unit.asset_id, trackers)
    for participant in unit.participants:
        participant.committed(version)
    return True, applied.result


def _snapshots(unit: Unit, applied: Applied) -> list:
    """The snapshots ``applied`` stores in its transaction: its rebuilt trackers, or (in snapshot mode)
    every tracker it appended to."""
    if applied.rebuilt:
        return [snapshot_of(cid, est, applied.head) for cid, est in applied.rebuilt.items()]
    if snapshots.log_mode():
        return []
    return [snapshot_of(cid, unit.trackers[cid], applied.head, tracker_store.parameters_stored(unit.trackers[cid]))
            for cid in unit.trackers if cid in applied.appended]


def _abandon(unit: Unit) -> None:
    """After a lost or failed write: what the attempt changed in memory is dropped."""
    tracker_store.tracker_cache().drop(unit.asset_id)
    for participant in unit.participants:
        participant.abandoned()
