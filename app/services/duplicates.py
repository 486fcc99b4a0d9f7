"""Telling a batch's new measurements from duplicates and conflicts (SPEC §5, exactly once).

A client may send a measurement again (a retry after a lost answer, a replayed
stream), so every measurement is classified before it is applied:

* a *duplicate* carries the client id of a stored measurement with the same
  component, cycles and value, or (without an id, or with one not used yet)
  repeats a stored measurement's component, cycles and value: it is answered,
  not applied again;
* a *conflict* (409) reuses a client id for other content or the id of a
  retracted measurement, gives another value at cycles already measured, or
  is not after its component's last applied cycles (cycles increase per
  component);
* anything else is new.

Because cycles increase per component, a measurement after its component's
last applied cycles can only repeat a stored one through its client id, so the
usual stream (no id, always later cycles) is classified without reading the
database at all. The measurements of the batch itself count as stored as soon as
they are applied, so a measurement repeated within one batch is a duplicate too.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from sqlalchemy import or_, select
from sqlalchemy.engine import Connection

from app.db.models import Measurement, table_of
from app.estimation import Estimator
from app.schemas.measurements import MeasurementIn
from app.services.errors import Conflict


@dataclass(frozen=True)
class Reading:
    """What a measurement is compared by: its component, cycles and value (and whether it was retracted)."""

    component: str
    cycles: float
    value: float
    retracted: bool = False


def needs_read(items: Sequence[MeasurementIn], sessions: dict[str, Estimator]) -> bool:
    """Whether classifying ``items`` needs the database (:func:`_could_repeat`), or a component is unknown."""
    if any(m.component not in sessions for m in items):
        return True
    cycles, ids = _could_repeat(items, sessions)
    return bool(cycles or ids)


def _could_repeat(items: Sequence[MeasurementIn], sessions: dict[str, Estimator]) -> tuple[set, set]:
    """(cycles, client ids) by which the batch could repeat stored measurements.

    Cycles strictly increase per component, so a measurement after its
    component's last applied cycles can only repeat a stored one through its
    client id; for the usual stream (no id, no old cycles value) both are empty.
    """
    cycles = {m.cycles for m in items if sessions[m.component].updates and m.cycles <= sessions[m.component].cycles}
    return cycles, {m.id for m in items if m.id is not None}


@dataclass
class Classifier:
    """What a batch is classified against: each component's last applied cycles, and the
    stored measurements the batch could repeat, by client id and by (component, cycles)."""

    last: dict[str, float | None]
    by_client: dict[str, Reading] = field(default_factory=dict)
    by_cycles: dict[tuple[str, float], Reading] = field(default_factory=dict)

    @classmethod
    def read(cls, conn: Connection | None, asset_id: str, items: Sequence[MeasurementIn],
             sessions: dict[str, Estimator]) -> Classifier:
        """The classifier of ``items`` on ``sessions``; the stored measurements they could repeat are
        read on ``conn`` (None: the batch needs no read), and nothing is read when they can repeat none."""
        # a new life before its first reading: the engine refuses what lies before the renewal
        classifier = cls({cid: (est.cycles if est.updates and not est.awaiting_first_reading_of_life else None)
                          for cid, est in sessions.items()})
        if conn is None:
            return classifier
        cycles, ids = _could_repeat(items, sessions)
        if not cycles and not ids:
            return classifier
        table = table_of(Measurement)
        by_cycles, by_id = table.c.cycles.in_(cycles), table.c.client_id.in_(ids)
        clause = by_id if not cycles else by_cycles if not ids else or_(by_cycles, by_id)
        rows = conn.execute(
            select(table.c.client_id, table.c.component_id, table.c.cycles, table.c.value, table.c.retracted_at)
            .where(table.c.asset_id == asset_id, clause)
        ).all()
        classifier.by_client = {r.client_id: Reading(r.component_id, r.cycles, r.value, r.retracted_at is not None)
                                for r in rows if r.client_id}
        # a retracted reading no longer holds its cycles: another may be measured there
        classifier.by_cycles = {(r.component_id, r.cycles): Reading(r.component_id, r.cycles, r.value)
                                for r in rows if r.retracted_at is None}
        return classifier

    def is_duplicate(self, m: MeasurementIn) -> bool:
        """True for a duplicate of an applied measurement, False for a new one; Conflict otherwise
        (its field locations relative to the measurement)."""
        this = Reading(m.component, m.cycles, m.value)
        if m.id is not None and m.id in self.by_client:
            if self.by_client[m.id].retracted:
                raise Conflict(
                    f"measurement id {m.id!r} belongs to a retracted measurement; send the reading with a new id",
                    errors=[{"loc": ["id"], "msg": "id of a retracted measurement"}])
            if self.by_client[m.id] == this:
                return True
            raise Conflict(f"measurement id {m.id!r} was already applied with different content",
                           errors=[{"loc": ["id"], "msg": "id already used for another measurement"}])
        known = self.by_cycles.get((m.component, m.cycles))
        if known is not None:
            if known.value == m.value:
                return True
            raise Conflict(
                f"component {m.component!r} already has value {known.value!r} at cycles {m.cycles!r}",
                errors=[{"loc": ["value"], "msg": "conflicts with the value already applied"}])
        last = self.last[m.component]
        if last is not None and m.cycles <= last:
            raise Conflict(
                f"cycles must increase per component: {m.component!r} was last measured at {last!r}",
                errors=[{"loc": ["cycles"], "msg": f"not after the last applied cycles {last!r}"}])
        return False

    def applied(self, m: MeasurementIn) -> None:
        """Count ``m`` as stored from now on: the batch's later measurements are classified against it."""
        self.last[m.component] = m.cycles
        known = Reading(m.component, m.cycles, m.value)
        self.by_cycles[(m.component, m.cycles)] = known
        if m.id is not None:
            self.by_client[m.id] = known
