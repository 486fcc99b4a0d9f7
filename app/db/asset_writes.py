"""The transaction of every change to an asset: one version-checked write (SPEC §5).

Whatever the change (a batch of readings, a retraction, a correction, a replay, load records,
a renewal, a reconfiguration), what it stores is the same kind of thing: the asset's
version bumped only if it is still the version the change was computed at, its log rows
(records appended, or one changed), and the rows of its participants (history, alert events,
webhook outbox, an audit record; the snapshots a change must store with it). Any writer of the
asset in another process that committed first makes the version check fail; then nothing is
written and the change is computed again.

Every statement is a Core statement compiled once per dialect and run on the driver's cursor
(:mod:`app.db.driver`: through Core each would cost several times its SQL). Parameters are
made before the write turn is taken (:meth:`Rows.of`, the ``*_rows`` helpers), so the turn,
which every writer of every worker queues for, is held for the statements and the commit
alone. :func:`store` runs a prepared :class:`AssetWrites` either in the change's own
transaction (an exclusive attempt, which holds the write turn or the asset's row lock from
its read on) or in the next shared transaction of the group committer
(:mod:`app.db.group_commit`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Protocol

from sqlalchemy import bindparam, delete, update
from sqlalchemy.engine import Connection, Dialect, Engine

from app.db.driver import DriverStatement, driver_cursor, insert_all_columns
from app.db.models import (
    Asset,
    Component,
    ComponentParameters,
    HistoryEntry,
    LifeRecord,
    LoadRecord,
    Measurement,
    MeasurementChange,
    table_of,
)
from app.db.session import committer_for

_ASSETS, _COMPONENTS, _PARAMETERS = table_of(Asset), table_of(Component), table_of(ComponentParameters)
_MEASUREMENTS, _HISTORY = table_of(Measurement), table_of(HistoryEntry)
_LOADS, _LIFE = table_of(LoadRecord), table_of(LifeRecord)


class Write(Protocol):
    """Rows one part of a change adds to its transaction, their parameters made beforehand."""

    def write(self, cursor: Any) -> None: ...


class Check(Protocol):
    """A condition the transaction must still meet when it runs (read in it), else nothing is written."""

    def current(self, cursor: Any) -> bool: ...


@dataclass(frozen=True)
class Rows:
    """One statement run once for each of its rows (nothing for none)."""

    statement: DriverStatement
    rows: list[tuple | dict]

    @classmethod
    def of(cls, statement: DriverStatement, values: Iterable[Mapping[str, Any]]) -> Rows:
        return cls(statement, [statement.parameters(v) for v in values])

    def write(self, cursor: Any) -> None:
        self.statement.run_many(cursor, self.rows)


@dataclass(frozen=True)
class ComponentSnapshot:
    """One component's session as a snapshot row stores it."""

    component_id: str
    #: the snapshot without its parameters (``Estimator.to_bytes(detach_parameters=True)``)
    state: bytes
    last_cycles: float | None
    n_measurements: int
    #: the asset's last record the snapshot holds
    seq: int
    #: the platform it was made on (app.estimation.platform)
    platform: dict[str, Any]
    #: (digest, snapshot) of the parameters when the database may not hold them yet, else None
    parameters: tuple[str, bytes] | None = None


@dataclass(frozen=True)
class Statements:
    bump_version: DriverStatement
    insert_measurements: DriverStatement
    retract_measurement: DriverStatement
    correct_measurement: DriverStatement
    insert_change: DriverStatement
    insert_loads: DriverStatement
    delete_load: DriverStatement
    update_load: DriverStatement
    insert_life_records: DriverStatement
    delete_life_record: DriverStatement
    #: a component's current settings after a life record (SPEC §8): count, scale, unit, flags
    update_component_settings: DriverStatement
    update_asset_system: DriverStatement
    insert_history: DriverStatement
    delete_history_from: DriverStatement
    save_snapshot: DriverStatement
    #: Rewrites a parameter row only when its digest changed (no page is written otherwise).
    save_parameters: DriverStatement


@lru_cache(maxsize=16)
def statements(dialect: Dialect) -> Statements:
    """The change statements compiled for ``dialect``."""
    def compiled(statement: Any) -> DriverStatement:
        return DriverStatement(statement, dialect)

    return Statements(
        bump_version=compiled(
            update(_ASSETS)
            .where(_ASSETS.c.id == bindparam("b_asset"), _ASSETS.c.version == bindparam("b_version"))
            .values(version=bindparam("b_next"), retracted_measurements=bindparam("b_retracted"))),
        insert_measurements=compiled(insert_all_columns(_MEASUREMENTS)),
        retract_measurement=compiled(
            update(_MEASUREMENTS)
            .where(_MEASUREMENTS.c.asset_id == bindparam("b_asset"), _MEASUREMENTS.c.seq == bindparam("b_seq"))
            .values(retracted_at=bindparam("b_at"))),
        correct_measurement=compiled(
            update(_MEASUREMENTS)
            .where(_MEASUREMENTS.c.asset_id == bindparam("b_asset"), _MEASUREMENTS.c.seq == bindparam("b_seq"))
            .values(value=bindparam("b_value"), sigma_m=bindparam("b_sigma"), treatment=bindparam("b_treatment"))),
        insert_change=compiled(insert_all_columns(table_of(MeasurementChange))),
        insert_loads=compiled(insert_all_columns(_LOADS)),
        delete_load=compiled(delete(_LOADS).where(_LOADS.c.asset_id == bindparam("b_asset"),
                                                  _LOADS.c.id == bindparam("b_id"))),
        update_load=compiled(
            update(_LOADS).where(_LOADS.c.asset_id == bindparam("b_asset"), _LOADS.c.id == bindparam("b_id"))
            .values(cycles=bindparam("b_cycles"), kind=bindparam("b_kind"), value=bindparam("b_value"),
                    stress_ratio=bindparam("b_ratio"))),
        insert_life_records=compiled(insert_all_columns(_LIFE)),
        delete_life_record=compiled(delete(_LIFE).where(_LIFE.c.asset_id == bindparam("b_asset"),
                                                        _LIFE.c.id == bindparam("b_id"))),
        update_component_settings=compiled(
            update(_COMPONENTS)
            .where(_COMPONENTS.c.asset_id == bindparam("b_asset"), _COMPONENTS.c.id == bindparam("b_id"))
            .values(n_particles=bindparam("b_n"), disturbance_scale=bindparam("b_scale"), unit_id=bindparam("b_unit"),
                    initial=bindparam("b_initial"), unit_removed=bindparam("b_removed"))),
        update_asset_system=compiled(update(_ASSETS).where(_ASSETS.c.id == bindparam("b_asset"))
                                     .values(system_id=bindparam("b_system"))),
        insert_history=compiled(insert_all_columns(_HISTORY)),
        delete_history_from=compiled(
            delete(_HISTORY).where(_HISTORY.c.asset_id == bindparam("b_asset"),
                                   _HISTORY.c.component_id == bindparam("b_id"),
                                   _HISTORY.c.seq >= bindparam("b_from"))),
        save_snapshot=compiled(snapshot_update(_COMPONENTS.c.asset_id == bindparam("b_asset"))),
        save_parameters=compiled(
            update(_PARAMETERS)
            .where(_PARAMETERS.c.asset_id == bindparam("b_asset"),
                   _PARAMETERS.c.component_id == bindparam("b_id"),
                   _PARAMETERS.c.digest != bindparam("b_digest"))
            .values(digest=bindparam("b_digest"), snapshot=bindparam("b_snapshot"))),
    )


def snapshot_update(*where: Any) -> Any:
    """An UPDATE storing a component's snapshot (its binds named as :func:`snapshot_values` names them)."""
    return (update(_COMPONENTS)
            .where(_COMPONENTS.c.id == bindparam("b_id"), *where)
            .values(state=bindparam("b_state"), last_cycles=bindparam("b_last"),
                    n_measurements=bindparam("b_count"), snapshot_seq=bindparam("b_seq"),
                    snapshot_platform=bindparam("b_platform")))


def snapshot_values(asset_id: str, s: ComponentSnapshot) -> dict[str, Any]:
    return {"b_asset": asset_id, "b_id": s.component_id, "b_state": s.state, "b_last": s.last_cycles,
            "b_count": s.n_measurements, "b_seq": s.seq, "b_platform": s.platform}


def parameter_values(asset_id: str, s: ComponentSnapshot) -> dict[str, Any]:
    if s.parameters is None:
        raise ValueError("the snapshot's parameters are stored already")
    return {"b_asset": asset_id, "b_id": s.component_id, "b_digest": s.parameters[0], "b_snapshot": s.parameters[1]}


def snapshot_rows(dialect: Dialect, asset_id: str, snapshots: Sequence[ComponentSnapshot]) -> list[Write]:
    """The writes storing ``snapshots`` in the change's transaction (its version check guards them)."""
    sql = statements(dialect)
    return [Rows.of(sql.save_snapshot, [snapshot_values(asset_id, s) for s in snapshots]),
            Rows.of(sql.save_parameters, [parameter_values(asset_id, s) for s in snapshots if s.parameters])]


def history_rows(dialect: Dialect, asset_id: str, rows: list[dict[str, Any]],
                 replaced_from: Mapping[str, int] | None = None) -> list[Write]:
    """Insert history rows; first, for a rebuild, delete each rebuilt component's rows from its first
    rebuilt record on (``replaced_from``: component → seq)."""
    sql = statements(dialect)
    writes: list[Write] = []
    if replaced_from:
        writes.append(Rows.of(sql.delete_history_from, [{"b_asset": asset_id, "b_id": cid, "b_from": seq}
                                                        for cid, seq in replaced_from.items()]))
    writes.append(Rows.of(sql.insert_history, rows))
    return writes


@dataclass(frozen=True)
class AssetWrites:
    """What one change stores, as the driver's parameters of each statement, in order."""

    dialect: Dialect
    #: the asset version the change was computed at (the bump checks it)
    version: int
    bump: tuple | dict
    #: read in the transaction before anything is written; one that fails writes nothing
    checks: tuple[Check, ...]
    writes: tuple[Write, ...]

    @classmethod
    def prepare(cls, dialect: Dialect, asset_id: str, version: int, retracted: int,
                writes: Sequence[Write], checks: Sequence[Check] = ()) -> AssetWrites:
        """The writes of a change on ``asset_id`` computed at ``version``, which leaves ``retracted``
        measurements retracted."""
        bump = statements(dialect).bump_version.parameters(
            {"b_asset": asset_id, "b_version": version, "b_next": version + 1, "b_retracted": retracted})
        return cls(dialect, version, bump, tuple(checks), tuple(writes))


def store(engine: Engine, writes: AssetWrites, conn: Connection | None = None, exclusive: bool = False) -> bool:
    """Write and commit ``writes``; False (nothing written) when another writer bumped the version first.

    ``conn`` is the transaction the change read in, if it read. An ``exclusive`` change writes
    in it and commits or rolls it back: it has held the write turn (or the asset's row lock)
    since that read, so no one else can have written. Otherwise the read transaction is ended,
    its connection returned to the pool, and the writes join the group committer's next shared
    transaction.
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
        # the pool's, and changes holding theirs while they wait could leave it none.
        conn.close()
    return committer_for(engine).submit(lambda cursor: write(cursor, writes))


def write(cursor: Any, writes: AssetWrites) -> bool:
    """The change's statements on a DB-API cursor in the caller's transaction; False (nothing
    written) when a check fails or another writer bumped the version first."""
    if not all(check.current(cursor) for check in writes.checks):
        return False
    if statements(writes.dialect).bump_version.run(cursor, writes.bump) != 1:
        return False
    for part in writes.writes:
        part.write(cursor)
    return True
