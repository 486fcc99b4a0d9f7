"""Load records: a component's declared load history, as a change to its asset (SPEC §7; docs/duty.md).

A record says: from ``cycles`` on, this component runs at this load. The sessions integrate the
Paris rate through the records between two readings (app.estimation.load_history) and count their
clock, ``as_of_cycles``, to the latest record. Records are an input like the readings and are
stored like them, through the write unit (app.services.write_unit): all or nothing per batch,
idempotent by ``id`` (or, without one, by component and cycles), tenant-scoped.

A record at or after a component's last reading changes no posterior: the session takes the new
history and the next reading integrates through it. A record before the last reading (historian
data often arrives late), and any ``PATCH`` or ``DELETE`` that moves the history there, replays the
component from its configuration and all its readings through the new history, in one
transaction with the history rows and alert events derived again from the first reading it
changes (as a measurement correction does, app.services.corrections): the session is then bit for
bit the one a component that received everything in cycle order has (same seed, same platform).
"""

from __future__ import annotations

import math
from collections.abc import Generator, Sequence
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.engine import Connection, Engine
from sqlalchemy.orm import Session

from app.db import asset_reads
from app.db.asset_writes import Rows, Write, statements
from app.db.models import LoadRecord, utcnow
from app.estimation import Estimator
from app.estimation.duty import load_ratio
from app.observability import LOAD_RECORDS
from app.schemas.loads import LoadRecordIn, LoadRecordPatch
from app.services import write_unit
from app.services.assets import get_asset
from app.services.errors import Conflict, Invalid, NotFound
from app.services.locks import COMPUTE_TURN
from app.services.participants import Step
from app.services.rebuild import apply_record, fresh_estimator, give_loads, is_reading, step_of
from app.services.write_unit import Applied, Start


@dataclass(frozen=True)
class Load:
    """A record's content: what the session integrates and what makes two records the same."""

    component_id: str
    cycles: float
    kind: str
    value: float
    stress_ratio: float | None

    @classmethod
    def of(cls, item: LoadRecordIn) -> Load:
        kind, value = _kind_value(item.load)
        return cls(item.component, float(item.cycles), kind, value, item.stress_ratio)


@dataclass
class LoadsResult:
    applied: int = 0
    duplicates: int = 0
    replayed: list[str] = field(default_factory=list)
    #: every component's state after the change, in the asset's component order
    states: dict[str, dict[str, Any]] = field(default_factory=dict)


def _kind_value(load: Any) -> tuple[str, float]:
    if load.delta_sigma_mpa is not None:
        return "delta_sigma_mpa", float(load.delta_sigma_mpa)
    return "delta_p_n", float(load.delta_p_n)



def apply_loads(engine: Engine, tenant: str, asset_id: str, items: Sequence[LoadRecordIn]) -> LoadsResult:
    """Store a batch of load records, all or nothing (SPEC §7). Raises NotFound, Invalid (at the item's
    field) or Conflict (a record that contradicts a stored one); nothing is stored then."""
    result: LoadsResult = write_unit.run(engine, tenant, asset_id, LoadChange(added=list(items)))
    return result


def delete_load(engine: Engine, tenant: str, asset_id: str, record_id: int) -> LoadsResult:
    """Remove one stored record; replays its component when the record lay before its last reading."""
    result: LoadsResult = write_unit.run(engine, tenant, asset_id, LoadChange(removed=record_id))
    return result


def patch_load(engine: Engine, tenant: str, asset_id: str, record_id: int, patch: LoadRecordPatch) -> LoadsResult:
    """Change one stored record (the fields given); replays its component when the change reaches back
    before its last reading."""
    result: LoadsResult = write_unit.run(engine, tenant, asset_id, LoadChange(patched=(record_id, patch)))
    return result


@dataclass
class LoadChange:
    """Load records added, or one removed or patched, as a change: the components' histories replaced,
    and a component replayed from its first reading after the earliest cycle count that changed."""

    added: list[LoadRecordIn] = field(default_factory=list)
    removed: int | None = None
    patched: tuple[int, LoadRecordPatch] | None = None
    reads_sessions = True

    def from_cache(self, sessions: dict[str, Estimator]) -> bool:
        return False  # the stored records are read to classify the new ones

    # -------------------------------------------------------------- prepare
    def prepare(self, start: Start) -> dict[str, int] | None:
        """Check the records against the components and the stored ones; each component's new history
        and, for one whose history changed before its last reading, the reading it replays from."""
        conn = _reader(start)
        sessions = start.sessions
        self._result = LoadsResult()
        self._at = utcnow()
        stored = list(asset_reads.loads(conn, start.asset_id))
        self._rows: list[dict[str, Any]] = []
        self._writes: list[tuple[str, dict[str, Any]]] = []
        histories: dict[str, dict[float, Load]] = {cid: {} for cid in sessions}
        for r in stored:
            if r.component_id in histories:
                histories[r.component_id][float(r.cycles)] = Load(r.component_id, float(r.cycles), r.kind,
                                                                  float(r.value), r.stress_ratio)
        changed: dict[str, float] = {}  # component → the earliest cycle count whose load changed
        if self.added:
            self._add(start, stored, histories, changed)
        else:
            self._change_one(start, stored, histories, changed)
        self._histories = {cid: sorted(h.values(), key=lambda x: x.cycles) for cid, h in histories.items()}
        self._changed = changed
        # a component replays when its history changed before its last reading
        self._replay: dict[str, int] = {}
        if any(sessions[cid].updates and at < sessions[cid].cycles for cid, at in changed.items()):
            records = asset_reads.log(conn, start.asset_id)
            self._records = records
            for cid, at in changed.items():
                est = sessions[cid]
                if est.updates and at < est.cycles:
                    first = next(m.seq for m in records if m.component_id == cid and is_reading(m) and m.cycles > at)
                    self._replay[cid] = int(first)
            self._components = {c.id: c for c in asset_reads.components(conn, start.asset_id)}
        return dict(self._replay) if self._replay else None

    def _add(self, start: Start, stored: Sequence[Any], histories: dict[str, dict[float, Load]],
             changed: dict[str, float]) -> None:
        sessions = start.sessions
        by_client = {r.client_id: r for r in stored if r.client_id is not None}
        seen: dict[str, Load] = {}
        for i, item in enumerate(self.added):
            if item.component not in sessions:
                raise Invalid.at(["component"], f"asset has no component {item.component!r} "
                                                  f"(components: {', '.join(sessions)})").of_item(i)
            load = Load.of(item)
            try:
                load_ratio(sessions[item.component].model, load.kind, load.value)
            except ValueError as exc:
                raise Invalid.at(["load"], str(exc)).of_item(i) from None
            if item.id is not None:
                earlier = seen.get(item.id)
                if earlier is None and item.id in by_client:
                    r = by_client[item.id]
                    earlier = Load(r.component_id, float(r.cycles), r.kind, float(r.value), r.stress_ratio)
                if earlier is not None:
                    if earlier != load:
                        raise Conflict(f"load record id {item.id!r} was stored with other content; "
                                       "send a new id, or PATCH the stored record").of_item(i)
                    self._result.duplicates += 1
                    continue
                seen[item.id] = load
            held = histories[load.component_id].get(load.cycles)
            if held is not None:
                if held == load:
                    self._result.duplicates += 1
                    continue
                raise Conflict(f"component {load.component_id!r} has a load record at {load.cycles:g} "
                               "cycles already; PATCH or DELETE it to change it").of_item(i)
            histories[load.component_id][load.cycles] = load
            changed[load.component_id] = min(changed.get(load.component_id, math.inf), load.cycles)
            self._rows.append({"asset_id": start.asset_id, "component_id": load.component_id,
                               "client_id": item.id, "cycles": load.cycles, "kind": load.kind, "value": load.value,
                               "stress_ratio": load.stress_ratio, "received_at": self._at})
            self._result.applied += 1

    def _change_one(self, start: Start, stored: Sequence[Any], histories: dict[str, dict[float, Load]],
                    changed: dict[str, float]) -> None:
        record_id = self.removed if self.removed is not None else self.patched[0]  # type: ignore[index]
        row = next((r for r in stored if r.id == record_id), None)
        if row is None:
            raise NotFound(f"asset {start.asset_id!r} has no load record {record_id}")
        cid, old = row.component_id, float(row.cycles)
        history = histories[cid]
        del history[old]
        if self.removed is not None:
            changed[cid] = old
            self._writes.append(("delete", {"b_asset": start.asset_id, "b_id": record_id}))
            self._result.applied = 1
            return
        patch = self.patched[1]  # type: ignore[index]
        kind, value = (row.kind, float(row.value)) if patch.load is None else _kind_value(patch.load)
        cycles = old if patch.cycles is None else float(patch.cycles)
        ratio = row.stress_ratio if patch.stress_ratio is None else patch.stress_ratio
        try:
            load_ratio(start.sessions[cid].model, kind, value)
        except ValueError as exc:
            raise Invalid.at(["body", "load"], str(exc)) from None
        if cycles in history:
            raise Conflict(f"component {cid!r} has a load record at {cycles:g} cycles already")
        history[cycles] = Load(cid, cycles, kind, value, ratio)
        changed[cid] = min(old, cycles)
        self._writes.append(("update", {"b_asset": start.asset_id, "b_id": record_id, "b_cycles": cycles,
                                        "b_kind": kind, "b_value": value, "b_ratio": ratio}))
        self._result.applied = 1

    # ---------------------------------------------------------------- steps
    def steps(self, start: Start) -> Generator[Step, None, None]:
        """Each changed component takes its new history; one whose history changed before its last reading
        is replayed from scratch through it (steps from its first changed reading on)."""
        sessions = start.sessions
        self._rebuilt: dict[str, Estimator] = {}
        for cid in self._changed:
            if cid not in self._replay:
                with COMPUTE_TURN:
                    give_loads(sessions[cid], self._histories[cid])
                continue
            est = fresh_estimator(self._components[cid])
            give_loads(est, self._histories[cid])
            first = self._replay[cid]
            for m in self._records:
                if m.component_id != cid:
                    continue
                with COMPUTE_TURN:
                    applied = apply_record(est, m)
                    if m.seq >= first:
                        yield step_of(est, m, applied)
            self._rebuilt[cid] = est

    def applied(self, start: Start) -> Applied:
        sql, result = statements(start.engine.dialect), self._result
        log: list[Write] = []
        if self._rows:
            log.append(Rows.of(sql.insert_loads, self._rows))
        for action, params in self._writes:
            log.append(Rows.of(sql.delete_load if action == "delete" else sql.update_load, [params]))
        result.replayed = list(self._rebuilt)
        result.states = {cid: (self._rebuilt.get(cid) or est).state() for cid, est in start.sessions.items()}
        head = asset_reads.last_seq(_reader(start), start.asset_id) if self._rebuilt else 0
        return Applied(result, log=log, rebuilt=dict(self._rebuilt), retracted=start.retracted, head=head)

    def committed(self, result: LoadsResult) -> None:
        LOAD_RECORDS.inc(result.applied)


def list_loads(session: Session, tenant: str, asset_id: str, component: str | None, limit: int,
               offset: int) -> tuple[list[LoadRecord], int]:
    """The asset's load records, by component and cycles (one component's with ``component``)."""
    asset = get_asset(session, tenant, asset_id)
    where = [LoadRecord.asset_id == asset_id]
    if component is not None:
        if component not in {c.id for c in asset.components}:
            raise Invalid.at(["query", "component"], f"asset has no component {component!r}")
        where.append(LoadRecord.component_id == component)
    total = session.scalar(select(func.count()).select_from(LoadRecord).where(*where))
    rows = session.scalars(select(LoadRecord).where(*where).order_by(LoadRecord.component_id, LoadRecord.cycles,
                                                                     LoadRecord.id).limit(limit).offset(offset)).all()
    return list(rows), int(total or 0)


def public(r: LoadRecord) -> dict[str, Any]:
    """A stored record as the API shows it."""
    return {"record_id": r.id, "id": r.client_id, "component": r.component_id, "cycles": r.cycles,
            "load": {r.kind: r.value}, "stress_ratio": r.stress_ratio, "received_at": r.received_at}


def _reader(start: Start) -> Connection:
    if start.conn is None:
        raise RuntimeError("a load change reads the asset and never starts from the cache")
    return start.conn
