"""Retracting and correcting stored measurements (docs/sessions.md "Retracting and correcting").

The stored records are an asset's truth and its sessions follow from them. A retraction or a
correction of one measurement therefore rebuilds that component's session from its configuration
and the records that remain, each applied as it was (its stored treatment, app.estimation.guard),
so the session is bit for bit the one an asset that never saw the retracted reading would have
(same seed). A corrected value is applied under the component's outlier policy like a new reading
(``force`` as for a new reading).

A change is one change to its asset (app.services.write_unit): its transaction writes the
change to the measurement row, an audit record, the rebuilt snapshot (the log changed before its
head, so the snapshot stored before may hold the old reading), and the participants' rows: the
component's history from the changed measurement on (the rows before it stand) and its alert
events derived again from there. The other components of the asset are not touched. A retracted
measurement keeps its row and its number (``seq``); it no longer counts, and its cycles may be
measured again.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.engine import Connection, Engine, Row
from sqlalchemy.orm import Session

from app.db import asset_reads
from app.db.asset_writes import Rows, statements
from app.db.models import MeasurementChange, table_of, utcnow
from app.estimation import Estimator
from app.estimation.guard import ReadingRefused
from app.observability import MEASUREMENT_CHANGES
from app.schemas.corrections import MeasurementChangePublic
from app.services import write_unit
from app.services.assets import get_asset
from app.services.errors import Conflict, Invalid, NotFound
from app.services.locks import COMPUTE_TURN
from app.services.participants import Step
from app.services.rebuild import apply_record, attach_loads, fresh_estimator, is_reading, step_of
from app.services.write_unit import Applied, Start

ACTIONS = ("retract", "correct")
_CHANGES = table_of(MeasurementChange)


@dataclass(frozen=True)
class Changed:
    """A change made: the measurement row after it, its audit record and the component's rebuilt state."""

    measurement: Row[Any]
    record: Row[Any]
    state: dict[str, Any]


def _reading(value: float, sigma_m: float | None, treatment: str) -> dict[str, Any]:
    return {"value": value, "sigma_m": sigma_m, "treatment": treatment}


def change_measurement(engine: Engine, tenant: str, key_name: str, asset_id: str, seq: int, action: str,
                       value: float | None = None, sigma_m: float | None = None, force: bool = False) -> Changed:
    """Retract measurement ``seq`` of the asset, or correct its value and/or sigma_m, and rebuild.

    Raises NotFound (no such asset for the tenant, or no such measurement), Conflict (already
    retracted) or Invalid (a corrected value the guards refuse); nothing is stored then.
    """
    if action not in ACTIONS:
        raise ValueError(f"unknown action {action!r}")
    change = Correction(tenant, key_name, seq, action, value, sigma_m, force)
    state: dict[str, Any] = write_unit.run(engine, tenant, asset_id, change)
    with engine.connect() as conn:  # the rows as committed (the audit record's id is the database's)
        row = asset_reads.measurement(conn, asset_id, seq)
        record = conn.execute(select(_CHANGES).where(_CHANGES.c.asset_id == asset_id, _CHANGES.c.seq == seq,
                                                     _CHANGES.c.changed_at == change.at)
                              .order_by(_CHANGES.c.id.desc()).limit(1)).one()
    if row is None:  # pragma: no cover - the asset was deleted right after the change
        raise NotFound(f"asset {asset_id!r} has no measurement {seq}")
    return Changed(row, record, state)


@dataclass
class Correction:
    """A retraction or correction of one stored measurement, as a change: its component rebuilt."""

    tenant: str
    key_name: str
    seq: int
    action: str
    value: float | None
    sigma_m: float | None
    force: bool
    reads_sessions = False

    def __post_init__(self) -> None:
        self.at: datetime = utcnow()

    def from_cache(self, sessions: dict[str, Estimator]) -> bool:
        return False

    def prepare(self, start: Start) -> dict[str, int]:
        """Read the measurement, its component and the component's records; the rebuild starts at ``seq``."""
        conn = _reader(start)
        row = asset_reads.measurement(conn, start.asset_id, self.seq)
        if row is None:
            raise NotFound(f"asset {start.asset_id!r} has no measurement {self.seq}")
        if row.retracted_at is not None:
            raise Conflict(f"measurement {self.seq} was retracted at {row.retracted_at.isoformat()}")
        self._row = row
        self._component = next(c for c in asset_reads.components(conn, start.asset_id) if c.id == row.component_id)
        self._records = [m for m in asset_reads.log(conn, start.asset_id) if m.component_id == row.component_id]
        self._value = row.value if self.value is None else float(self.value)
        self._sigma_m = row.sigma_m if self.sigma_m is None else float(self.sigma_m)
        self._treatment = row.treatment
        self._est = fresh_estimator(self._component)
        attach_loads({row.component_id: self._est}, asset_reads.loads(conn, start.asset_id))
        return {row.component_id: self.seq}

    def steps(self, start: Start) -> Generator[Step, None, None]:
        """The component's session rebuilt without the measurement (retract) or with its new reading
        (correct). Records before it are applied without steps (their history and events stand)."""
        est, row = self._est, self._row
        for m in self._records:
            with COMPUTE_TURN:
                if m.seq < row.seq:
                    apply_record(est, m)
                    continue
                if not is_reading(m):  # a life record after it
                    yield step_of(est, m, apply_record(est, m))
                    continue
                if m.seq == row.seq:
                    if self.action == "retract":
                        continue
                    self._treatment = applied = _apply_correction(est, m, self._value, self._sigma_m, self.force)
                else:
                    applied = apply_record(est, m)
                yield Step(row.component_id, est, est.state(), applied, m.seq, m.cycles, m.received_at)

    def applied(self, start: Start) -> Applied:
        """The measurement row changed, its audit record, and the rebuilt session (stored with them)."""
        row, sql = self._row, statements(start.engine.dialect)
        before = _reading(row.value, row.sigma_m, row.treatment)
        if self.action == "retract":
            change = Rows.of(sql.retract_measurement, [{"b_asset": start.asset_id, "b_seq": self.seq, "b_at": self.at}])
            after = None
        else:
            change = Rows.of(sql.correct_measurement, [{"b_asset": start.asset_id, "b_seq": self.seq,
                                                        "b_value": self._value, "b_sigma": self._sigma_m,
                                                        "b_treatment": self._treatment}])
            after = _reading(self._value, self._sigma_m, self._treatment)
        record = Rows.of(sql.insert_change, [{
            "asset_id": start.asset_id, "component_id": row.component_id, "seq": self.seq, "action": self.action,
            "before": before, "after": after, "tenant": self.tenant, "key_name": self.key_name,
            "changed_at": self.at}])
        return Applied(self._est.state(), log=[change, record], rebuilt={row.component_id: self._est},
                       retracted=start.retracted + (self.action == "retract"),
                       head=asset_reads.last_seq(_reader(start), start.asset_id))

    def committed(self, result: dict[str, Any]) -> None:
        MEASUREMENT_CHANGES.labels(self.action).inc()


def _apply_correction(est: Estimator, m: Any, value: float, sigma_m: float | None, force: bool) -> str:
    """The corrected reading, applied under the policy like a new one; Invalid if the guards refuse it."""
    try:
        return est.update(m.cycles, value, sigma_m=sigma_m, force=force)
    except ReadingRefused as exc:
        raise Invalid(str(exc), errors=[{"loc": ["value"], "msg": str(exc)}],
                      extra={"reading": {"component": m.component_id, **exc.check.as_dict()}}) from None
    except ValueError as exc:
        raise Invalid.at([], str(exc)) from exc


def measurement_changes(session: Session, tenant: str, asset_id: str, limit: int,
                        offset: int) -> tuple[list[MeasurementChange], int]:
    """The asset's audit records, oldest first."""
    get_asset(session, tenant, asset_id)
    where = MeasurementChange.asset_id == asset_id
    total = session.scalar(select(func.count()).select_from(MeasurementChange).where(where))
    rows = session.scalars(select(MeasurementChange).where(where).order_by(MeasurementChange.id)
                           .limit(limit).offset(offset)).all()
    return list(rows), int(total or 0)


def _reader(start: Start) -> Connection:
    """The change's read transaction (it never starts from the cache: ``reads_sessions`` is False)."""
    if start.conn is None:
        raise RuntimeError("this change reads the asset and never starts from the cache")
    return start.conn


def change_public(r: MeasurementChange) -> MeasurementChangePublic:
    """The audit record of a retraction or correction as the API answers it."""
    return MeasurementChangePublic(id=r.id, component=r.component_id, seq=r.seq, action=r.action,
                                   before=r.before, after=r.after, key_name=r.key_name, changed_at=r.changed_at)
