"""The alert part of a change's transaction: events, the webhook outbox, the rules' generation (docs/alerts.md).

* :class:`GenerationCheck` reads the tenant's generation of rules and webhooks in the
  transaction: a change evaluated with rules that changed since writes nothing and is computed
  again.
* :class:`EventWrites` inserts the events a change derived. A change that appends records
  inserts them all; a rebuild (replay, retraction, correction) derives the events of what it
  rebuilt again, and in its transaction the stored live events of that range are compared
  with them: one derived again (same rule, component, record and type) keeps its row and id,
  one no longer derived is marked ``superseded_at``, and only the others are inserted.
* :class:`OutboxWrites` inserts one ``webhook_deliveries`` row per subscribed webhook for each
  event inserted.

Every statement is compiled once per dialect and run on the driver's cursor, like the rest of
the change (app.db.asset_writes).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from functools import lru_cache
from typing import Any

from sqlalchemy import bindparam, select, update
from sqlalchemy.engine import Dialect

from app.db.driver import DriverStatement, insert_all_columns
from app.db.models import AlertConfig, AlertEvent, WebhookDelivery, table_of

_CONFIGS, _EVENTS, _DELIVERIES = table_of(AlertConfig), table_of(AlertEvent), table_of(WebhookDelivery)


@dataclass(frozen=True)
class _Statements:
    generation: DriverStatement
    insert_event: DriverStatement
    insert_delivery: DriverStatement
    stored_from: DriverStatement
    supersede: DriverStatement


@lru_cache(maxsize=16)
def _statements(dialect: Dialect) -> _Statements:
    return _Statements(
        generation=DriverStatement(select(_CONFIGS.c.generation).where(_CONFIGS.c.tenant == bindparam("b_tenant")),
                                   dialect),
        insert_event=DriverStatement(insert_all_columns(_EVENTS), dialect),
        insert_delivery=DriverStatement(insert_all_columns(_DELIVERIES), dialect),
        stored_from=DriverStatement(
            select(_EVENTS.c.position, _EVENTS.c.rule_id, _EVENTS.c.component_id, _EVENTS.c.seq, _EVENTS.c.type)
            .where(_EVENTS.c.asset_id == bindparam("b_asset"), _EVENTS.c.component_id == bindparam("b_id"),
                   _EVENTS.c.superseded_at.is_(None), _EVENTS.c.seq >= bindparam("b_from")), dialect),
        supersede=DriverStatement(update(_EVENTS).where(_EVENTS.c.position == bindparam("b_position"))
                                  .values(superseded_at=bindparam("b_at")), dialect),
    )


@dataclass(frozen=True)
class GenerationCheck:
    """The tenant's rules and webhooks are still those of ``generation`` (read in the transaction)."""

    dialect: Dialect
    tenant: str
    generation: int

    def current(self, cursor: Any) -> bool:
        sql = _statements(self.dialect).generation
        cursor.execute(sql.sql, sql.parameters({"b_tenant": self.tenant}))
        row = cursor.fetchone()
        return int(row[0] if row else 0) == self.generation


def _key(e: Mapping[str, Any]) -> tuple[str, str, int, str]:
    return (e["rule_id"], e["component_id"], int(e["seq"]), e["type"])


@dataclass
class EventWrites:
    """Insert the events a change derived; for a rebuild, only those not stored already.

    ``rederived`` maps each rebuilt component to the first record whose events were derived
    again, and ``derivable`` names the rules whose stored events there are compared (the rules
    readings decide); empty for a change that appends records. ``extra`` events are inserted
    whatever is stored (a rebuild's ``rebuilt`` events). After :meth:`write`, ``inserted`` holds
    the rows inserted.
    """

    dialect: Dialect
    asset_id: str
    derived: list[dict[str, Any]]
    rederived: Mapping[str, int] = field(default_factory=dict)
    derivable: frozenset[str] = frozenset()
    extra: list[dict[str, Any]] = field(default_factory=list)
    #: when a rebuild writes: the time its superseded and re-inserted events get
    at: datetime | None = None
    inserted: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        # an append knows its rows now: their parameters are made before the write turn
        self._prepared = None if self.rederived else self._parameters([*self.derived, *self.extra])

    def _parameters(self, rows: Iterable[dict[str, Any]]) -> list[tuple | dict]:
        sql = _statements(self.dialect).insert_event
        return [sql.parameters(e) for e in rows]

    def write(self, cursor: Any) -> None:
        sql = _statements(self.dialect)
        if self._prepared is not None:
            self.inserted = [*self.derived, *self.extra]
            sql.insert_event.run_many(cursor, self._prepared)
            return
        stored = []
        for component, start in self.rederived.items():
            cursor.execute(sql.stored_from.sql, sql.stored_from.parameters(
                {"b_asset": self.asset_id, "b_id": component, "b_from": start}))
            stored += [row for row in cursor.fetchall() if row[1] in self.derivable]
        derived = {_key(e): e for e in self.derived}
        kept = {(rule, component, int(seq), kind) for _, rule, component, seq, kind in stored}
        gone = [position for position, rule, component, seq, kind in stored
                if (rule, component, int(seq), kind) not in derived]
        sql.supersede.run_many(cursor, [sql.supersede.parameters({"b_position": p, "b_at": self.at}) for p in gone])
        new = [{**e, "created_at": self.at or e["created_at"]} for key, e in derived.items() if key not in kept]
        self.inserted = [*new, *self.extra]
        sql.insert_event.run_many(cursor, self._parameters(self.inserted))


def delivery_rows(subscriptions: Sequence[tuple[str, frozenset[str]]], events: Iterable[Mapping[str, Any]],
                  at: datetime) -> list[dict[str, Any]]:
    """One pending outbox row per event per webhook subscribed to its type."""
    return [{"webhook_id": hook, "event_id": e["id"], "status": "pending", "attempts": 0, "created_at": at,
             "next_attempt_at": at, "claimed_until": None, "claim": None, "last_attempt_at": None,
             "last_status": None, "last_error": None, "delivered_at": None}
            for e in events for hook, kinds in subscriptions if e["type"] in kinds]


@dataclass
class OutboxWrites:
    """The outbox rows of the events ``events`` inserted (run after it, in the same transaction)."""

    dialect: Dialect
    events: EventWrites
    #: (webhook id, the event types it takes)
    subscriptions: tuple[tuple[str, frozenset[str]], ...]
    at: datetime
    rows: int = 0

    def __post_init__(self) -> None:
        self._prepared = (None if self.events.rederived else self._parameters([*self.events.derived,
                                                                               *self.events.extra]))

    def _parameters(self, events: Iterable[Mapping[str, Any]]) -> list[tuple | dict]:
        sql = _statements(self.dialect).insert_delivery
        return [sql.parameters(d) for d in delivery_rows(self.subscriptions, events, self.at)]

    def write(self, cursor: Any) -> None:
        rows = self._prepared if self._prepared is not None else self._parameters(self.events.inserted)
        _statements(self.dialect).insert_delivery.run_many(cursor, rows)
        self.rows = len(rows)


def insert_events(dialect: Dialect, cursor: Any, events: list[dict[str, Any]],
                  subscriptions: Sequence[tuple[str, frozenset[str]]], at: datetime) -> None:
    """Insert ``events`` and their outbox rows outside a change (a deleted rule's clearing events)."""
    sql = _statements(dialect)
    sql.insert_event.run_many(cursor, [sql.insert_event.parameters(e) for e in events])
    sql.insert_delivery.run_many(cursor, [sql.insert_delivery.parameters(d)
                                          for d in delivery_rows(subscriptions, events, at)])
