"""What the write unit and the session loader read of an asset (SPEC §5 sessions).

An asset's *log* is its records in the order applied: its live measurements by ``seq``, each
with the treatment it was applied with, and each component's life records (SPEC §8:
reconfigurations and renewals, :class:`LifeEntry`) right after the component's last reading
they follow. A component's session is its latest snapshot
(``components.state``, holding every record up to ``snapshot_seq``) and the log's records of
that component after it, replayed. These are the statements that read them, built once
(building one costs about as much as running it); every row is a plain Core row.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import bindparam, func, select
from sqlalchemy.engine import Connection

from app.db.models import (
    Asset,
    Component,
    ComponentParameters,
    LifeRecord,
    LoadRecord,
    Measurement,
    System,
    table_of,
)

_ASSETS, _COMPONENTS = table_of(Asset), table_of(Component)
_PARAMETERS, _MEASUREMENTS = table_of(ComponentParameters), table_of(Measurement)
_LOADS, _LIFE, _SYSTEMS = table_of(LoadRecord), table_of(LifeRecord), table_of(System)

_HEAD = (select(_ASSETS.c.tenant, _ASSETS.c.version, _ASSETS.c.retracted_measurements, _ASSETS.c.seed)
         .where(_ASSETS.c.id == bindparam("b_asset")))
_HEAD_FOR_UPDATE = _HEAD.with_for_update()
_VERSION = select(_ASSETS.c.version).where(_ASSETS.c.id == bindparam("b_asset"))
_SNAPSHOTS = (
    select(_COMPONENTS.c.id, _COMPONENTS.c.state, _PARAMETERS.c.snapshot.label("parameters"),
           _COMPONENTS.c.snapshot_seq, _COMPONENTS.c.snapshot_platform)
    .select_from(_COMPONENTS.outerjoin(_PARAMETERS, (_PARAMETERS.c.asset_id == _COMPONENTS.c.asset_id)
                                       & (_PARAMETERS.c.component_id == _COMPONENTS.c.id)))
    .where(_COMPONENTS.c.asset_id == bindparam("b_asset")).order_by(_COMPONENTS.c.position)
)
#: What a record carries into a replay (and a rebuild's participants).
_RECORD = (_MEASUREMENTS.c.component_id, _MEASUREMENTS.c.seq, _MEASUREMENTS.c.cycles, _MEASUREMENTS.c.value,
           _MEASUREMENTS.c.sigma_m, _MEASUREMENTS.c.treatment, _MEASUREMENTS.c.received_at)
_LIVE = _MEASUREMENTS.c.retracted_at.is_(None)
_TAIL = (select(*_RECORD)
         .where(_MEASUREMENTS.c.asset_id == bindparam("b_asset"), _MEASUREMENTS.c.seq > bindparam("b_after"), _LIVE)
         .order_by(_MEASUREMENTS.c.seq))
_LOG = select(*_RECORD).where(_MEASUREMENTS.c.asset_id == bindparam("b_asset"), _LIVE).order_by(_MEASUREMENTS.c.seq)
_CONFIG = (select(_COMPONENTS.c.id, _COMPONENTS.c.position, _COMPONENTS.c.model, _COMPONENTS.c.estimator,
                  _COMPONENTS.c.n_particles, _COMPONENTS.c.disturbance_scale, _COMPONENTS.c.seed,
                  _COMPONENTS.c.fleet, _COMPONENTS.c.state, _COMPONENTS.c.rebuilt_on_other_platform,
                  _COMPONENTS.c.initial, _COMPONENTS.c.unit_id, _COMPONENTS.c.unit_removed, _COMPONENTS.c.method)
           .where(_COMPONENTS.c.asset_id == bindparam("b_asset")).order_by(_COMPONENTS.c.position))
_LOAD_HISTORY = (select(_LOADS).where(_LOADS.c.asset_id == bindparam("b_asset"))
                 .order_by(_LOADS.c.component_id, _LOADS.c.cycles))
_LIFE_RECORDS = select(_LIFE).where(_LIFE.c.asset_id == bindparam("b_asset")).order_by(_LIFE.c.id)
_MEASUREMENT = (select(_MEASUREMENTS)
                .where(_MEASUREMENTS.c.asset_id == bindparam("b_asset"), _MEASUREMENTS.c.seq == bindparam("b_seq")))


def head(conn: Connection, asset_id: str, lock_row: bool = False) -> Any:
    """The asset's (tenant, version, retracted_measurements, seed), or None.

    ``lock_row`` reads it ``FOR UPDATE`` (a row lock until the transaction ends; SQLite, which
    has none, is read plainly: its write turn keeps other writers out instead).
    """
    query = _HEAD_FOR_UPDATE if lock_row and conn.dialect.name != "sqlite" else _HEAD
    return conn.execute(query, {"b_asset": asset_id}).first()


def version(conn: Connection, asset_id: str) -> int | None:
    """The asset's version alone (None once it is gone)."""
    value = conn.execute(_VERSION, {"b_asset": asset_id}).scalar()
    return None if value is None else int(value)


def snapshots(conn: Connection, asset_id: str) -> Sequence[Any]:
    """Each component's (id, state, parameters, snapshot_seq, snapshot_platform), in component order."""
    return conn.execute(_SNAPSHOTS, {"b_asset": asset_id}).all()


def records_after(conn: Connection, asset_id: str, after: int) -> Sequence[Any]:
    """The asset's live records after record ``after``, in order (every component's)."""
    return conn.execute(_TAIL, {"b_asset": asset_id, "b_after": after}).all()


@dataclass(frozen=True)
class LifeEntry:
    """A life record in an asset's log (SPEC §8). ``seq`` is the asset's record it comes after (0:
    before any), so a rebuild from a record on knows whether the entry lies in what it rebuilds."""

    component_id: str
    seq: int
    cycles: float
    received_at: datetime
    record: Any


def log(conn: Connection, asset_id: str) -> list[Any]:
    """The asset's whole live log, in order: its measurements, and its life records merged in."""
    readings = conn.execute(_LOG, {"b_asset": asset_id}).all()
    return merged(readings, life_records(conn, asset_id))


def merged(readings: Sequence[Any], records: Sequence[Any]) -> list[Any]:
    """``readings`` (by seq) with each life record placed right after the last reading of its component
    at or before its ``after_cycles`` (first when None), records after the same reading by id."""
    if not records:
        return list(readings)
    cycles: dict[str, list[float]] = {}
    seqs: dict[str, list[int]] = {}
    for m in readings:  # a component's live readings rise in cycles as in seq
        cycles.setdefault(m.component_id, []).append(float(m.cycles))
        seqs.setdefault(m.component_id, []).append(int(m.seq))
    keyed: list[tuple[tuple[int, int, int], Any]] = [((int(m.seq), 0, 0), m) for m in readings]
    for r in records:
        anchor = 0
        if r.after_cycles is not None:
            k = bisect.bisect_right(cycles.get(r.component_id, []), float(r.after_cycles))
            anchor = seqs[r.component_id][k - 1] if k else 0
        keyed.append(((anchor, 1, int(r.id)), LifeEntry(r.component_id, anchor, float(r.cycles), r.created_at, r)))
    keyed.sort(key=lambda pair: pair[0])
    return [entry for _, entry in keyed]


_LAST_READING = (select(_MEASUREMENTS.c.cycles, _MEASUREMENTS.c.seq)
                 .where(_MEASUREMENTS.c.asset_id == bindparam("b_asset"),
                        _MEASUREMENTS.c.component_id == bindparam("b_component"), _LIVE)
                 .order_by(_MEASUREMENTS.c.seq.desc()).limit(1))
_SYSTEM = (select(_SYSTEMS.c.tenant, _SYSTEMS.c.coupling, _SYSTEMS.c.revision)
           .where(_SYSTEMS.c.id == bindparam("b_system")))
_BUDGET = select(_ASSETS.c.particle_budget, _ASSETS.c.system_id).where(_ASSETS.c.id == bindparam("b_asset"))


def last_reading_cycles(conn: Connection, asset_id: str, component_id: str) -> float | None:
    """The cycles of the component's last live reading (None before any): where a life record made now
    follows it in the log."""
    return last_reading(conn, asset_id, component_id)[1]


def last_reading(conn: Connection, asset_id: str, component_id: str) -> tuple[int, float | None]:
    """(seq, cycles) of the component's last live reading; (0, None) before any."""
    row = conn.execute(_LAST_READING, {"b_asset": asset_id, "b_component": component_id}).first()
    return (0, None) if row is None else (int(row.seq), float(row.cycles))


def system_coupling(conn: Connection, system_id: str) -> Any:
    """A system's (tenant, coupling, revision) now; None when there is none."""
    return conn.execute(_SYSTEM, {"b_system": system_id}).first()


def budget(conn: Connection, asset_id: str) -> Any:
    """The asset's (particle_budget, system_id)."""
    return conn.execute(_BUDGET, {"b_asset": asset_id}).one()


def life_records(conn: Connection, asset_id: str) -> Sequence[Any]:
    """The asset's life records (SPEC §8), oldest first."""
    return conn.execute(_LIFE_RECORDS, {"b_asset": asset_id}).all()


def loads(conn: Connection, asset_id: str) -> Sequence[Any]:
    """The asset's load records (SPEC §7), by component and cycles."""
    return conn.execute(_LOAD_HISTORY, {"b_asset": asset_id}).all()


def components(conn: Connection, asset_id: str) -> Sequence[Any]:
    """Each component's configuration (what a fresh session is built from), in component order."""
    return conn.execute(_CONFIG, {"b_asset": asset_id}).all()


def measurement(conn: Connection, asset_id: str, seq: int) -> Any:
    """One stored measurement, retracted or not."""
    return conn.execute(_MEASUREMENT, {"b_asset": asset_id, "b_seq": seq}).first()


_LAST_SEQ = (select(func.coalesce(func.max(_MEASUREMENTS.c.seq), 0))
             .where(_MEASUREMENTS.c.asset_id == bindparam("b_asset")))


def last_seq(conn: Connection, asset_id: str) -> int:
    """The asset's last record (retracted or not; 0 before any): what a rebuilt snapshot holds up to."""
    return int(conn.execute(_LAST_SEQ, {"b_asset": asset_id}).scalar_one())
