"""Applying a batch of readings to the components' trackers, durably and exactly once (SPEC §5).

A batch is one change to its asset (app.services.write_unit): every reading is classified (new,
duplicate, or 409 conflict: app.services.duplicates) and the new ones are applied to the
trackers in memory, each reported to the participants (history, alert evaluation); then one
transaction stores the raw readings with the participants' rows. All or nothing: a reading the
guards refuse, or a conflict, refuses the batch and nothing is stored.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from sqlalchemy.engine import Engine

from app.db.asset_writes import Rows, Write, statements
from app.db.models import utcnow
from app.estimation import Estimator
from app.estimation.guard import ReadingRefused
from app.observability import (
    ESTIMATOR_UPDATE_SECONDS,
    MEASUREMENT_DUPLICATES,
    MEASUREMENTS_APPLIED,
    MEASUREMENTS_GUARDED,
    MEASUREMENTS_REFUSED,
)
from app.schemas.assets import MeasurementIn
from app.services import write_unit
from app.services.duplicates import Classifier, needs_read
from app.services.errors import Invalid, ServiceError
from app.services.locks import COMPUTE_TURN
from app.services.write_unit import Applied, Unit


@dataclass
class Outcome:
    """What happened to one measurement, with its component's state right after it."""

    component: str
    cycles: float
    applied: bool
    duplicate: bool
    state: dict[str, Any]


@dataclass
class BatchResult:
    applied: int = 0
    duplicates: int = 0
    outcomes: list[Outcome] = field(default_factory=list)
    #: every component's state after the batch, in the asset's component order
    states: dict[str, dict[str, Any]] = field(default_factory=dict)


def apply_measurements(engine: Engine, tenant: str, asset_id: str, items: Sequence[MeasurementIn]) -> BatchResult:
    """Apply a batch all-or-nothing; raises NotFound, Invalid or Conflict without storing anything.

    An error about one item carries its index in ``items`` (``ServiceError.item``) and field
    locations relative to it; the web layer says where the items were in the request.
    """
    result: BatchResult = write_unit.run(engine, tenant, asset_id, Ingest(items))
    MEASUREMENTS_APPLIED.inc(result.applied)
    return result


def _of_item(exc: ServiceError, i: int) -> ServiceError:
    """``exc`` marked as the failure of item ``i``."""
    exc.item = i
    return exc


@dataclass
class Ingest:
    """A batch of readings as a change: new records appended to the asset's log."""

    items: Sequence[MeasurementIn]
    reads_trackers = True

    def from_cache(self, trackers: dict[str, Estimator]) -> bool:
        """The usual stream (readings after each component's last cycles, no client ids) needs no read."""
        return not needs_read(self.items, trackers)

    def apply(self, unit: Unit) -> Applied:
        """Classify and apply the batch in memory; every applied reading is one update of its tracker.

        A reading the guards refuse (app.estimation.guard) refuses the batch: 422 at its ``value``,
        with the guards' reading in the problem's ``reading`` member.
        """
        trackers = unit.trackers
        for i, m in enumerate(self.items):
            if m.component not in trackers:
                raise _of_item(Invalid.at(["component"], f"asset has no component {m.component!r} "
                                                         f"(components: {', '.join(trackers)})"), i)
        classifier = Classifier.read(unit.conn, unit.asset_id, self.items, trackers)
        unit.begin()
        result = BatchResult()
        seq = sum(est.updates for est in trackers.values()) + unit.retracted
        rows: list[dict[str, Any]] = []
        appended: dict[str, list[tuple[int, datetime]]] = {}
        received_at = utcnow()
        for i, m in enumerate(self.items):
            est = trackers[m.component]
            try:
                duplicate = classifier.is_duplicate(m)
            except ServiceError as exc:
                raise _of_item(exc, i) from None
            if duplicate:
                result.duplicates += 1
                MEASUREMENT_DUPLICATES.inc()
                state = result.states.get(m.component) or est.state()
                result.states[m.component] = state
                result.outcomes.append(Outcome(m.component, m.cycles, False, True, state))
                continue
            with COMPUTE_TURN:
                start = time.perf_counter()
                try:
                    treatment = est.update(m.cycles, m.value, sigma_m=m.sigma_m, force=m.force)
                except ReadingRefused as exc:
                    MEASUREMENTS_REFUSED.labels(exc.check.verdict).inc()
                    raise _of_item(Invalid(str(exc), errors=[{"loc": ["value"], "msg": str(exc)}], extra={
                        "reading": {"item": i, "component": m.component, **exc.check.as_dict()}}), i) from None
                except ValueError as exc:
                    raise _of_item(Invalid.at([], str(exc)), i) from exc
                ESTIMATOR_UPDATE_SECONDS.observe(time.perf_counter() - start)
                seq += 1
                state = unit.step(m.component, est, treatment, seq, m.cycles, received_at)
            if treatment != "normal":
                MEASUREMENTS_GUARDED.labels(treatment).inc()
            classifier.applied(m)
            rows.append({"asset_id": unit.asset_id, "component_id": m.component, "seq": seq, "client_id": m.id,
                         "cycles": m.cycles, "value": m.value, "sigma_m": m.sigma_m,
                         "timestamp": m.timestamp, "received_at": received_at, "treatment": treatment,
                         "retracted_at": None})
            appended.setdefault(m.component, []).append((seq, received_at))
            result.applied += 1
            result.states[m.component] = state
            result.outcomes.append(Outcome(m.component, m.cycles, True, False, state))
        result.states = {cid: result.states[cid] if cid in result.states else est.state()
                         for cid, est in trackers.items()}
        log: list[Write] = [Rows.of(statements(unit.engine.dialect).insert_measurements, rows)] if rows else []
        return Applied(result, log=log, appended=appended, retracted=unit.retracted, head=seq)
