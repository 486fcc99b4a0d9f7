"""Life records: renewals of a component, and the lives they divide its log into (SPEC §8.2; docs/reconfiguration.md).

A renewal ``{"cycles", "kind", "crack_m", "note"?}`` ends the component's current life at
``cycles`` and starts the next from a fresh crack (app.estimation.lifecycle). It is a record in
the component's log like a reading, stored through the write unit (app.services.write_unit)
with the component's snapshot in the same transaction, so the session loaded next holds it
and a replay of the log gives it bit for bit. A reading of the new life may be taken at the
renewal's cycles; one before them is a 409 that names the renewal. Only the last renewal can
be deleted, and only while its life has no live reading: the component is then replayed
without it.

Life ``k`` of a component runs from its ``(k−1)``-th renewal's cycles (included) to the next
renewal's (excluded); life 1 from cycle 0.
"""

from __future__ import annotations

import bisect
from collections.abc import Generator, Sequence
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import and_, false, or_, select
from sqlalchemy.engine import Connection, Engine
from sqlalchemy.orm import Session

from app.db import asset_reads
from app.db.asset_writes import Rows, Write, statements
from app.db.models import LifeRecord, utcnow
from app.estimation import Estimator
from app.schemas.life_records import RenewalCreate
from app.services import write_unit
from app.services.errors import Conflict, Invalid, NotFound
from app.services.locks import COMPUTE_TURN
from app.services.participants import Step
from app.services.rebuild import apply_record, attach_loads, fresh_estimator, is_reading, step_of
from app.services.write_unit import Applied, Start


@dataclass
class RenewalResult:
    record: dict[str, Any]
    duplicate: bool = False
    #: the component's state after the change
    state: dict[str, Any] = field(default_factory=dict)


def public(r: Any) -> dict[str, Any]:
    """A stored life record as the API shows it."""
    return {"record_id": int(r.id), "component": r.component_id, "kind": r.kind, "cycles": float(r.cycles),
            "life": int(r.life), "after_cycles": r.after_cycles, "created_at": r.created_at, **r.details}


def renewal_starts(records: Sequence[Any], component_id: str) -> list[float]:
    """The cycles each later life of the component starts at (life k ≥ 2 at index k − 2)."""
    return [float(r.cycles) for r in records if r.component_id == component_id and r.kind == "renewal"]


def life_at(starts: Sequence[float], cycles: float) -> int:
    """The life a reading at ``cycles`` belongs to: a renewal's own cycles open its life."""
    return 1 + bisect.bisect_right(list(starts), float(cycles))


def renew(engine: Engine, tenant: str, asset_id: str, component_id: str, body: RenewalCreate) -> RenewalResult:
    """Store a renewal of the component (SPEC §8.2). Raises NotFound, Invalid or Conflict; nothing is
    stored then. The same renewal sent again is answered as a duplicate."""
    result: RenewalResult = write_unit.run(engine, tenant, asset_id, RenewalChange(component_id, body))
    return result


def delete_renewal(engine: Engine, tenant: str, asset_id: str, component_id: str, record_id: int) -> RenewalResult:
    """Delete the component's last renewal, whose life has no live reading; the component is replayed without it."""
    result: RenewalResult = write_unit.run(engine, tenant, asset_id, RenewalChange(component_id, None, record_id))
    return result


@dataclass
class RenewalChange:
    """A renewal added (``body``) or the last one removed (``removed``), as a change to the asset."""

    component_id: str
    body: RenewalCreate | None
    removed: int | None = None
    reads_sessions = True

    def from_cache(self, sessions: dict[str, Estimator]) -> bool:
        return False  # the stored records are read to check the renewal against them

    def prepare(self, start: Start) -> dict[str, int] | None:
        """Check the renewal (or the removal) against the component's records; None for a renewal added
        (a record appended), else the component's rebuild from the reading the renewal followed."""
        conn = _reader(start)
        cid = self.component_id
        if cid not in start.sessions:
            raise NotFound(f"asset {start.asset_id!r} has no component {cid!r}")
        self._records = [r for r in asset_reads.life_records(conn, start.asset_id) if r.component_id == cid]
        self._rebuilt: dict[str, Estimator] = {}
        self._log: list[Write] = []
        self._result: RenewalResult | None = None
        self._step: Step | None = None
        if self.body is not None:
            self._add(start, conn)
            return None
        return self._remove(start, conn)

    def _add(self, start: Start, conn: Connection) -> None:
        assert_body, cid = self.body, self.component_id
        if assert_body is None:
            raise RuntimeError("a renewal change without a body removes one")
        details = {"renewal": assert_body.kind, "crack_m": assert_body.crack_m.model_dump(),
                   "note": assert_body.note}
        cycles = float(assert_body.cycles)
        for r in self._records:
            if r.kind == "renewal" and float(r.cycles) == cycles:
                if dict(r.details) == details:
                    self._result = RenewalResult(public(r), duplicate=True, state=start.sessions[cid].state())
                    return
                raise Conflict(f"component {cid!r} has a renewal at {cycles:g} cycles already (record {r.id}) with "
                               "other content; DELETE it to change it",
                               errors=[{"loc": ["cycles"], "msg": "a renewal with other content is stored here"}])
        est = start.sessions[cid]
        if est.updates and cycles <= est.cycles:
            raise Conflict(f"component {cid!r} has readings up to {est.cycles:g} cycles; a renewal must come after "
                           "its last reading (retract the later readings first)",
                           errors=[{"loc": ["cycles"], "msg": f"not after the last reading at {est.cycles:g}"}])
        renewals = [r for r in self._records if r.kind == "renewal"]
        if renewals and cycles <= float(renewals[-1].cycles):
            raise Conflict(f"component {cid!r} was renewed at {float(renewals[-1].cycles):g} cycles (record "
                           f"{renewals[-1].id}); a later renewal must come after it",
                           errors=[{"loc": ["cycles"], "msg": "not after the last renewal"}])
        with COMPUTE_TURN:
            try:
                est.renew(cycles, assert_body.kind, assert_body.crack_m)
            except ValueError as exc:
                raise Invalid.at(["crack_m", "mean"], str(exc)) from None
        # the renewal follows the component's last live reading: its place in the log
        anchor, after = asset_reads.last_reading(conn, start.asset_id, cid)
        now = utcnow()
        row = {"asset_id": start.asset_id, "component_id": cid, "kind": "renewal", "cycles": cycles,
               "after_cycles": after, "life": est.life, "details": details, "created_at": now}
        self._step = Step(cid, est, est.state(), "renewal", anchor, cycles, now, life_record="renewal")
        self._log.append(Rows.of(statements(start.engine.dialect).insert_life_records, [row]))
        self._rebuilt[cid] = est
        self._result = RenewalResult({"record_id": None, "component": cid, "kind": "renewal", "cycles": cycles,
                                      "life": est.life, "after_cycles": row["after_cycles"],
                                      "created_at": row["created_at"], **details}, state=est.state())

    def _remove(self, start: Start, conn: Connection) -> dict[str, int]:
        cid = self.component_id
        row = next((r for r in self._records if int(r.id) == self.removed), None)
        if row is None or row.kind != "renewal":
            raise NotFound(f"component {cid!r} of asset {start.asset_id!r} has no renewal {self.removed}")
        last = [r for r in self._records if r.kind == "renewal"][-1]
        if int(last.id) != int(row.id):
            raise Conflict(f"renewal {row.id} is not the component's last (that is {last.id}); delete the later "
                           "ones first")
        est = start.sessions[cid]
        if est.life == int(row.life) and est.readings_in_life:
            raise Conflict(f"life {row.life} of component {cid!r} has {est.readings_in_life} reading(s); retract them "
                           "before deleting the renewal that starts it")
        if any(int(r.id) > int(row.id) for r in self._records):
            raise Conflict(f"component {cid!r} has life records after renewal {row.id}; delete them first")
        kept = [r for r in asset_reads.life_records(conn, start.asset_id) if int(r.id) != int(row.id)]
        readings = [m for m in asset_reads.log(conn, start.asset_id) if is_reading(m) and m.component_id == cid]
        component = next(c for c in asset_reads.components(conn, start.asset_id) if c.id == cid)
        fresh = fresh_estimator(component)
        attach_loads({cid: fresh}, asset_reads.loads(conn, start.asset_id))
        self._replayed = (fresh, asset_reads.merged(readings, [r for r in kept if r.component_id == cid]))
        self._log.append(Rows.of(statements(start.engine.dialect).delete_life_record,
                                 [{"b_asset": start.asset_id, "b_id": int(row.id)}]))
        self._result = RenewalResult(public(row))
        # its history and events are derived again from the reading it followed (its closing events go)
        self._from = asset_reads.last_reading(conn, start.asset_id, cid)[0]
        return {cid: self._from}

    def steps(self, start: Start) -> Generator[Step, None, None]:
        if self._step is not None:  # a renewal added: its step closes the component's open alerts
            with COMPUTE_TURN:
                yield self._step
        if self.removed is not None and self._result is not None and not self._result.duplicate:
            est, entries = self._replayed
            for m in entries:
                with COMPUTE_TURN:
                    applied = apply_record(est, m)
                    if m.seq >= self._from:
                        yield step_of(est, m, applied)
            self._rebuilt[self.component_id] = est
            self._result.state = est.state()

    def applied(self, start: Start) -> Applied:
        if self._result is None:
            raise RuntimeError("the change was not prepared")
        if self._result.duplicate:
            return Applied(self._result)
        head = asset_reads.last_seq(_reader(start), start.asset_id)
        return Applied(self._result, log=self._log, rebuilt=dict(self._rebuilt), retracted=start.retracted, head=head)

    def committed(self, result: RenewalResult) -> None:
        pass


def list_life_records(session: Session, asset_id: str, component: str, kind: str | None = None) -> list[LifeRecord]:
    """The component's life records, oldest first (renewals only with ``kind="renewal"``)."""
    where = [LifeRecord.asset_id == asset_id, LifeRecord.component_id == component]
    if kind is not None:
        where.append(LifeRecord.kind == kind)
    return list(session.scalars(select(LifeRecord).where(*where).order_by(LifeRecord.id)).all())


def asset_renewals(session: Session, asset_id: str) -> list[LifeRecord]:
    return list(session.scalars(select(LifeRecord).where(LifeRecord.asset_id == asset_id,
                                                         LifeRecord.kind == "renewal")
                                .order_by(LifeRecord.id)).all())


def life_filter(renewals: Sequence[Any], components: Sequence[str], life: int, cycles_column: Any,
                component_column: Any) -> Any:
    """A WHERE clause keeping the rows of ``components`` in their life ``life`` (by cycles)."""
    if life < 1:
        raise Invalid.at(["query", "life"], "life counts from 1")
    clauses = []
    for cid in components:
        starts = renewal_starts(renewals, cid)
        if life - 1 > len(starts):
            continue
        lo = 0.0 if life == 1 else starts[life - 2]
        parts = [component_column == cid, cycles_column >= lo]
        if life - 1 < len(starts):
            parts.append(cycles_column < starts[life - 1])
        clauses.append(and_(*parts))
    return or_(*clauses) if clauses else false()


def _reader(start: Start) -> Connection:
    if start.conn is None:
        raise RuntimeError("a renewal reads the asset and never starts from the cache")
    return start.conn
