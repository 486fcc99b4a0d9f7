"""The events of a rebuilt range derived again: the alert participant of a rebuild (docs/alerts.md).

A rebuild (``POST /replay``, a retraction or a correction) applies a component's records again
from a record on. The alerts open before that record (from the stored events) are where its
evaluation starts; every rule is decided again on each rebuilt state, under the rules as they
are now (:class:`app.services.alert_evaluator.Evaluator`). In the rebuild's transaction the
derived events are compared with the stored ones of the range (app.db.alert_writes.EventWrites):
those derived again keep their rows and ids, those no longer derived are marked
``superseded_at``, new ones are inserted (and delivered). ``engine_event: "rebuilt"`` rules are
raised on each rebuilt component by the rebuild itself (unless already open).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.engine import Connection, Dialect

from app.db.alert_writes import EventWrites, GenerationCheck, OutboxWrites
from app.db.asset_writes import Check, Write
from app.db.models import AlertEvent, table_of, utcnow
from app.observability import ALERT_EVENTS
from app.services import alert_rules, delivery_bell
from app.services.alert_evaluator import Evaluator, open_from_events
from app.services.alert_rules import Rule, TenantConfig, event_row
from app.services.participants import Step

_EVENTS = table_of(AlertEvent)


@dataclass
class Deriver:
    """The rebuilt components' events derived again from their first rebuilt record on (``start``)."""

    config: TenantConfig
    evaluator: Evaluator
    #: component → its first rebuilt record
    start: Mapping[str, int]
    #: component → the rules that apply to it (every rebuilt component, with or without rules)
    rules: dict[str, tuple[Rule, ...]]
    #: component → (seq, cycles) of its last rebuilt record
    last: dict[str, tuple[int, float]] = field(default_factory=dict)
    _events: EventWrites | None = None
    _outbox: OutboxWrites | None = None

    @classmethod
    def open(cls, conn: Connection, tenant: str, asset_id: str, fleets: Mapping[str, str | None],
             start: Mapping[str, int]) -> Deriver:
        """The deriver of a rebuild of ``start``'s components (component → first rebuilt record);
        ``fleets`` gives their fleets. Reads the rules and the alerts open before each start."""
        config = alert_rules.read_config(conn, tenant)
        candidates = config.candidates(asset_id)
        rules = {cid: tuple(r for r in candidates if r.applies(asset_id, cid, fleets[cid])) for cid in start}
        open_before: set[tuple[str, str]] = set()
        for cid, first in start.items():
            if rules[cid] and first > 0:
                open_before |= open_from_events(conn.execute(
                    select(_EVENTS.c.rule_id, _EVENTS.c.component_id, _EVENTS.c.type)
                    .where(_EVENTS.c.asset_id == asset_id, _EVENTS.c.component_id == cid,
                           _EVENTS.c.superseded_at.is_(None), _EVENTS.c.seq < first)
                    .order_by(_EVENTS.c.position)))
        evaluator = Evaluator(tenant, asset_id, {c: r for c, r in rules.items() if r}, open_before)
        return cls(config, evaluator, dict(start), rules)

    @property
    def active(self) -> bool:
        return bool(self.evaluator.rules)

    def observe(self, step: Step) -> None:
        self.last[step.component] = (step.seq, step.cycles)
        if self.active:
            self.evaluator.evaluate(step)

    def checks(self, dialect: Dialect) -> list[Check]:
        return [GenerationCheck(dialect, self.evaluator.tenant, self.config.generation)]

    def writes(self, dialect: Dialect) -> list[Write]:
        if not self.active:
            return []
        now = utcnow()
        derivable = frozenset(r.id for rules in self.rules.values() for r in rules if r.derivable)
        self._events = EventWrites(dialect, self.evaluator.asset_id, self.evaluator.events, self.start, derivable,
                                   self._rebuilt(now), at=now)
        self._outbox = OutboxWrites(dialect, self._events, self.config.webhooks, now)
        return [self._events, self._outbox]

    def _rebuilt(self, now: datetime) -> list[dict]:
        """``rebuilt`` rules: raised on each rebuilt component (unless already open)."""
        rows = []
        for cid in self.start:
            for rule in self.rules.get(cid, ()):
                if rule.derivable or (rule.id, cid) in self.evaluator.open:
                    continue
                seq, cycles = self.last.get(cid, (0, 0.0))
                rows.append(event_row(self.evaluator.tenant, rule.id, self.evaluator.asset_id, cid, seq, "raised",
                                      cycles, {"engine_event": "rebuilt", "happened": True}, now))
        return rows

    def committed(self, version: int) -> None:
        for e in self._events.inserted if self._events is not None else ():
            ALERT_EVENTS.labels(e["type"]).inc()
        alert_rules.forget(self.evaluator.tenant, self.evaluator.asset_id)
        if self._outbox is not None and self._outbox.rows:
            delivery_bell.ring()

    def abandoned(self) -> None:
        alert_rules.forget(self.evaluator.tenant, self.evaluator.asset_id)
