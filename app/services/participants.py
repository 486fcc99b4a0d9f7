"""What takes part in a change to an asset besides its log: the participants (docs/sessions.md).

The write unit (app.services.write_unit) tells every participant of a change about each record
the change applied (:class:`Step`: the session and its state right after it), then asks each
for the rows it adds to the change's transaction, and tells it when that transaction committed
or was given up. The participants are the history (:class:`History`, here), the alert
evaluation with its events and their webhook outbox rows (app.services.alert_evaluator for a
change that appends records, app.services.alert_deriver for a rebuild). Each writes its rows
one way, with the statements of app.db, whatever the change.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, Protocol

from sqlalchemy.engine import Dialect

from app.db.asset_writes import Check, Write, history_rows
from app.estimation import Estimator

HISTORY_KEYS = ("crack_m", "log10_c", "m", "disturbance", "ess", "predicted_crack_m", "margin_m", "degenerate",
                "life")


@dataclass(frozen=True)
class Step:
    """One record applied by a change: its component's session and state right after it."""

    component: str
    est: Estimator
    state: dict[str, Any]
    treatment: str
    seq: int
    cycles: float
    #: when the record was received (what alert rules compare their creation with)
    at: datetime
    #: a life record's kind (``renewal``, ``reconfiguration``; SPEC §8), None for a reading: it has no
    #: history row, and a renewal closes the component's open alerts
    life_record: str | None = None


class Participant(Protocol):
    def observe(self, step: Step) -> None: ...

    def checks(self, dialect: Dialect) -> list[Check]: ...

    def writes(self, dialect: Dialect) -> list[Write]: ...

    def committed(self, version: int) -> None: ...

    def abandoned(self) -> None: ...


def detected_shift(state: dict[str, Any]) -> dict[str, Any] | None:
    """The ``rate_shift`` event the reading that gave ``state`` detected (``estimator.shift`` on), else None."""
    shift = state.get("shift")
    last = None if shift is None else shift.get("last")
    return last if last is not None and last["cycles"] == state["cycles"] else None


def history_summary(state: dict[str, Any], treatment: str = "normal") -> dict[str, Any]:
    """The history row's summary of a component's state after one record applied so, with the
    ``rate_shift`` event the record detected, if any (docs/estimation.md "Undeclared shifts")."""
    out = {**{key: state.get(key) for key in HISTORY_KEYS}, "treatment": treatment}
    shift = detected_shift(state)
    if shift is not None:
        out["rate_shift"] = shift
    return out


@dataclass
class History:
    """The history rows of a change: one per applied record, with the state's summary.

    For a rebuild, ``replaced_from`` names each rebuilt component's first rebuilt record: its
    rows from there on are replaced (those before it stand).
    """

    asset_id: str
    replaced_from: Mapping[str, int] | None = None
    rows: list[dict[str, Any]] = field(default_factory=list)

    def observe(self, step: Step) -> None:
        if step.life_record is not None:
            return
        self.rows.append({"asset_id": self.asset_id, "component_id": step.component, "seq": step.seq,
                          "cycles": step.cycles, "summary": history_summary(step.state, step.treatment)})

    def checks(self, dialect: Dialect) -> list[Check]:
        return []

    def writes(self, dialect: Dialect) -> list[Write]:
        if not self.rows and not self.replaced_from:
            return []
        return history_rows(dialect, self.asset_id, self.rows, self.replaced_from)

    def committed(self, version: int) -> None:
        pass

    def abandoned(self) -> None:
        pass
