"""A batch of readings as a change to its asset (SPEC §5; app.services.write_unit runs it).

Every reading is classified (new, duplicate, or 409 conflict: app.services.duplicates) and the
new ones are applied to the sessions in memory, each yielded as a step for the participants
(history, alert evaluation); the unit's one transaction then stores the raw readings with the
participants' rows. All or nothing: a reading the guards refuse, or a conflict, refuses the batch
and nothing is stored.
"""

from __future__ import annotations

import time
from collections.abc import Generator, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from app.db.asset_writes import Rows, Write, statements
from app.db.models import utcnow
from app.estimation import Estimator
from app.estimation.guard import ReadingRefused
from app.estimation.lifecycle import BeforeLifeRecord
from app.observability import (
    ESTIMATOR_UPDATE_SECONDS,
    MEASUREMENT_DUPLICATES,
    MEASUREMENTS_APPLIED,
    MEASUREMENTS_GUARDED,
    MEASUREMENTS_REFUSED,
)
from app.schemas.measurements import MeasurementIn
from app.services.duplicates import Classifier, needs_read
from app.services.errors import Conflict, Invalid, ServiceError
from app.services.locks import COMPUTE_TURN
from app.services.participants import Step
from app.services.write_unit import Applied, Start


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



@dataclass
class Ingest:
    """A batch of readings as a change: new records appended to the asset's log."""

    items: Sequence[MeasurementIn]
    reads_sessions = True

    def from_cache(self, sessions: dict[str, Estimator]) -> bool:
        """The usual stream (readings after each component's last cycles, no client ids) needs no read."""
        return not needs_read(self.items, sessions)

    def prepare(self, start: Start) -> None:
        """Check the components and read the stored readings the batch could repeat."""
        sessions = start.sessions
        for i, m in enumerate(self.items):
            if m.component not in sessions:
                raise Invalid.at(["component"], f"asset has no component {m.component!r} "
                                                  f"(components: {', '.join(sessions)})").of_item(i)
        self._classifier = Classifier.read(start.conn, start.asset_id, self.items, sessions)
        self._result = BatchResult()
        self._rows: list[dict[str, Any]] = []
        self._appended: dict[str, list[tuple[int, datetime]]] = {}
        self._seq = sum(est.updates for est in sessions.values()) + start.retracted
        return None

    def steps(self, start: Start) -> Generator[Step, None, None]:
        """Classify and apply the batch in memory; every applied reading is one update of its session.

        A reading the guards refuse (app.estimation.guard) refuses the batch: 422 at its ``value``,
        with the guards' reading in the problem's ``reading`` member.
        """
        sessions, result, received_at = start.sessions, self._result, utcnow()
        for i, m in enumerate(self.items):
            est = sessions[m.component]
            try:
                duplicate = self._classifier.is_duplicate(m)
            except ServiceError as exc:
                raise exc.of_item(i) from None
            if duplicate:
                result.duplicates += 1
                MEASUREMENT_DUPLICATES.inc()
                state = result.states.get(m.component) or est.state()
                result.states[m.component] = state
                result.outcomes.append(Outcome(m.component, m.cycles, False, True, state))
                continue
            with COMPUTE_TURN:
                began = time.perf_counter()
                try:
                    treatment = est.update(m.cycles, m.value, sigma_m=m.sigma_m, force=m.force)
                except ReadingRefused as exc:
                    MEASUREMENTS_REFUSED.labels(exc.check.verdict).inc()
                    reading = {"item": i, "component": m.component, **exc.check.as_dict()}
                    raise Invalid(str(exc), errors=[{"loc": ["value"], "msg": str(exc)}],
                                  extra={"reading": reading}).of_item(i) from None
                except BeforeLifeRecord as exc:  # before a renewal, or before a reconfiguration's place
                    raise Conflict(str(exc), errors=[{"loc": ["cycles"], "msg": str(exc)}]).of_item(i) from None
                except ValueError as exc:
                    raise Invalid.at([], str(exc)).of_item(i) from exc
                ESTIMATOR_UPDATE_SECONDS.observe(time.perf_counter() - began)
                self._seq += 1
                state = est.state()
                yield Step(m.component, est, state, treatment, self._seq, m.cycles, received_at)
            if treatment != "normal":
                MEASUREMENTS_GUARDED.labels(treatment).inc()
            self._classifier.applied(m)
            self._rows.append({"asset_id": start.asset_id, "component_id": m.component, "seq": self._seq,
                               "client_id": m.id, "cycles": m.cycles, "value": m.value, "sigma_m": m.sigma_m,
                               "timestamp": m.timestamp, "received_at": received_at, "treatment": treatment,
                               "retracted_at": None})
            self._appended.setdefault(m.component, []).append((self._seq, received_at))
            result.applied += 1
            result.states[m.component] = state
            result.outcomes.append(Outcome(m.component, m.cycles, True, False, state))

    def applied(self, start: Start) -> Applied:
        """The readings as log rows (none when every one was a duplicate), and every component's state."""
        result = self._result
        result.states = {cid: result.states[cid] if cid in result.states else est.state()
                         for cid, est in start.sessions.items()}
        rows = self._rows
        log: list[Write] = [Rows.of(statements(start.engine.dialect).insert_measurements, rows)] if rows else []
        return Applied(result, log=log, appended=self._appended, retracted=start.retracted, head=self._seq)

    def committed(self, result: BatchResult) -> None:
        MEASUREMENTS_APPLIED.inc(result.applied)
