"""The write phase of a measurement request: one version-checked transaction (SPEC §5).

Once a request has been computed in memory, what it stores is always the same
handful of statements: bump the asset's version (only if it is still the version
the request was computed at), store each touched component's tracker snapshot
(and its parameter row when the parameters changed), insert the raw
measurements and their history rows, and the alert events and outbox rows that
came with them. Any writer of the asset in another process that committed
first makes the version check fail; then nothing is written and the request is
computed again.

The statements are Core statements compiled once per dialect and run on the
driver's cursor (:mod:`app.db.driver`: through Core each would cost several
times its SQL). Their parameters are made by :meth:`MeasurementWrites.prepare`
before the write turn is taken, so the turn, which every writer of every worker
queues for, is held for the statements and the commit alone. :func:`store`
runs them either in the request's own transaction (an exclusive request, which
holds the write turn or the asset's row lock from its read on) or in the next
shared transaction of the group committer (:mod:`app.db.group_commit`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Protocol

from sqlalchemy import bindparam, update
from sqlalchemy.engine import Connection, Dialect, Engine

from app.db.driver import DriverStatement, driver_cursor, insert_all_columns
from app.db.models import Asset, Component, ComponentParameters, HistoryEntry, Measurement, table_of
from app.db.session import committer_for

_ASSETS = table_of(Asset)
_COMPONENTS = table_of(Component)
_PARAMETERS = table_of(ComponentParameters)


@dataclass(frozen=True)
class ComponentSnapshot:
    """One component's tracker as the write phase stores it."""

    component_id: str
    #: the snapshot without its parameters (``Estimator.to_bytes(detach_parameters=True)``)
    state: bytes
    last_cycles: float
    n_measurements: int
    #: (digest, snapshot) of the parameters when the database may not hold them yet, else None
    parameters: tuple[str, bytes] | None = None


class CheckedWrites(Protocol):
    """Rows another part of the service adds to the transaction (the alert events), with the
    check that what they were computed from is still current."""

    def current(self, cursor: Any) -> bool: ...

    def write(self, cursor: Any) -> None: ...


@dataclass(frozen=True)
class _Statements:
    bump_version: DriverStatement
    save_snapshot: DriverStatement
    #: Rewrites a parameter row only when its digest changed (no page is written otherwise).
    save_parameters: DriverStatement
    insert_measurements: DriverStatement
    insert_history: DriverStatement


@lru_cache(maxsize=16)
def _statements(dialect: Dialect) -> _Statements:
    return _Statements(
        bump_version=DriverStatement(
            update(_ASSETS)
            .where(_ASSETS.c.id == bindparam("b_asset"), _ASSETS.c.version == bindparam("b_version"))
            .values(version=bindparam("b_next")), dialect),
        save_snapshot=DriverStatement(
            update(_COMPONENTS)
            .where(_COMPONENTS.c.asset_id == bindparam("b_asset"), _COMPONENTS.c.id == bindparam("b_id"))
            .values(state=bindparam("b_state"), last_cycles=bindparam("b_last"),
                    n_measurements=bindparam("b_count")), dialect),
        save_parameters=DriverStatement(
            update(_PARAMETERS)
            .where(_PARAMETERS.c.asset_id == bindparam("b_asset"),
                   _PARAMETERS.c.component_id == bindparam("b_id"),
                   _PARAMETERS.c.digest != bindparam("b_digest"))
            .values(digest=bindparam("b_digest"), snapshot=bindparam("b_snapshot")), dialect),
        insert_measurements=DriverStatement(insert_all_columns(table_of(Measurement)), dialect),
        insert_history=DriverStatement(insert_all_columns(table_of(HistoryEntry)), dialect),
    )


@dataclass(frozen=True)
class MeasurementWrites:
    """What one request stores, as the driver's parameters of each write statement.

    Made (values converted by their column types, the history summaries serialised)
    before the write turn is taken; :func:`write` only runs them.
    """

    dialect: Dialect
    #: the asset version the request was computed at (the bump checks it)
    version: int
    bump: tuple | dict
    snapshots: list[tuple | dict]
    parameters: list[tuple | dict]
    measurements: list[tuple | dict]
    history: list[tuple | dict]
    #: the alert events and outbox rows, and the check of the rules they were evaluated with
    alerts: CheckedWrites | None = None

    @classmethod
    def prepare(cls, dialect: Dialect, asset_id: str, version: int, snapshots: Sequence[ComponentSnapshot],
                measurements: list[dict[str, Any]], history: list[dict[str, Any]],
                alerts: CheckedWrites | None = None) -> MeasurementWrites:
        """The writes of a request on ``asset_id`` computed at ``version``.

        ``measurements`` and ``history`` are rows by column name, every column given.
        """
        sql = _statements(dialect)
        return cls(
            dialect=dialect,
            version=version,
            bump=sql.bump_version.parameters({"b_asset": asset_id, "b_version": version, "b_next": version + 1}),
            snapshots=[sql.save_snapshot.parameters({"b_asset": asset_id, "b_id": s.component_id, "b_state": s.state,
                                                     "b_last": s.last_cycles, "b_count": s.n_measurements})
                       for s in snapshots],
            parameters=[sql.save_parameters.parameters({"b_asset": asset_id, "b_id": s.component_id,
                                                        "b_digest": s.parameters[0], "b_snapshot": s.parameters[1]})
                        for s in snapshots if s.parameters is not None],
            measurements=[sql.insert_measurements.parameters(v) for v in measurements],
            history=[sql.insert_history.parameters(v) for v in history],
            alerts=alerts,
        )


def store(engine: Engine, writes: MeasurementWrites, conn: Connection | None = None,
          exclusive: bool = False) -> bool:
    """Write and commit ``writes``; False (nothing written) when another writer bumped the version first.

    ``conn`` is the transaction the request read in, if it read. An ``exclusive`` request
    writes in it and commits or rolls it back: it has held the write turn (or the asset's row
    lock) since that read, so no one else can have written. Otherwise the read transaction
    is ended, its connection returned to the pool, and the writes join the group committer's
    next shared transaction.
    """
    if exclusive:
        if conn is None:
            raise ValueError("an exclusive write needs the connection of the transaction it read in")
        written = write(driver_cursor(conn), writes)
        if written:
            conn.commit()
        else:
            conn.rollback()
        return written
    if conn is not None:
        # End the read and give its connection back before waiting: the committer needs one of
        # the pool's, and requests holding theirs while they wait could leave it none.
        conn.close()
    return committer_for(engine).submit(lambda cursor: write(cursor, writes))


def write(cursor: Any, writes: MeasurementWrites) -> bool:
    """The write phase on a DB-API cursor in the caller's transaction; False (nothing
    written) when another writer bumped the version first."""
    sql = _statements(writes.dialect)
    if writes.alerts is not None and not writes.alerts.current(cursor):
        return False  # the tenant's rules changed since they were evaluated: compute again
    if sql.bump_version.run(cursor, writes.bump) != 1:
        return False
    sql.save_snapshot.run_many(cursor, writes.snapshots)
    sql.save_parameters.run_many(cursor, writes.parameters)
    sql.insert_measurements.run_many(cursor, writes.measurements)
    sql.insert_history.run_many(cursor, writes.history)
    if writes.alerts is not None:
        writes.alerts.write(cursor)
    return True
