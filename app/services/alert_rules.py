"""Alert rules: creating, changing and deleting them within their limits, and each tenant's
configuration of rules and webhooks as the evaluation reads it (docs/alerts.md).

A tenant's rules and webhooks are cached per process at the tenant's *generation*
(``alert_configs``), which every change to a rule or webhook bumps in its transaction. A change
to an asset checks the generation in its own transaction (app.db.alert_writes.GenerationCheck),
so a worker that evaluated with stale rules loses its write and computes again.
"""

from __future__ import annotations

import heapq
import threading
import uuid
from collections import OrderedDict
from dataclasses import dataclass
from datetime import datetime
from functools import cached_property
from typing import Any, cast

from sqlalchemy import bindparam, func, select, text, true, update
from sqlalchemy.engine import Connection, CursorResult
from sqlalchemy.orm import Session

from app.config import get_settings
from app.db.alert_writes import insert_events
from app.db.driver import driver_cursor
from app.db.models import AlertConfig, AlertEvent, AlertRule, Asset, Component, Webhook, table_of, utcnow
from app.db.session import sqlite_write_turn
from app.schemas.alerts import AlertRuleChange, AlertRuleIn, AlertRulePublic
from app.services import delivery_bell
from app.services.errors import Invalid, NotFound
from app.services.tenancy import tenant_row

_CONFIGS, _RULES, _EVENTS = table_of(AlertConfig), table_of(AlertRule), table_of(AlertEvent)
_WEBHOOKS, _COMPONENTS = table_of(Webhook), table_of(Component)


@dataclass(frozen=True)
class Rule:
    id: str
    asset_id: str | None
    component: str | None
    fleet: str | None
    kind: str
    condition: dict[str, Any]
    hysteresis: float
    created_at: datetime

    def applies(self, asset_id: str, component: str, fleet: str | None) -> bool:
        return ((self.asset_id is None or self.asset_id == asset_id)
                and (self.component is None or self.component == component)
                and (self.fleet is None or self.fleet == fleet))

    @property
    def derivable(self) -> bool:
        """Whether readings decide it (a ``rebuilt`` rule is raised by rebuilds themselves)."""
        return not (self.kind == "engine_event" and self.condition["engine_event"] == "rebuilt")


@dataclass(frozen=True)
class TenantConfig:
    generation: int
    rules: tuple[Rule, ...]
    #: (webhook id, the event types it takes)
    webhooks: tuple[tuple[str, frozenset[str]], ...]

    @property
    def by_fleet(self) -> bool:
        return any(r.fleet is not None for r in self.rules)

    @cached_property
    def _scopes(self) -> tuple[dict[str, list[Rule]], list[Rule], dict[str, int]]:
        """(asset → its own rules, the rules for all assets or a fleet, rule → its place)."""
        own: dict[str, list[Rule]] = {}
        shared: list[Rule] = []
        for r in self.rules:
            (shared if r.asset_id is None else own.setdefault(r.asset_id, [])).append(r)
        return own, shared, {r.id: i for i, r in enumerate(self.rules)}

    def candidates(self, asset_id: str) -> list[Rule]:
        """The rules that may apply to ``asset_id`` (its own, and those for all assets or a fleet),
        in the tenant's order: what a reading looks through, whatever the tenant's other rules."""
        own, shared, place = self._scopes
        return list(heapq.merge(own.get(asset_id, ()), shared, key=lambda r: place[r.id]))

    def applying(self, asset_id: str, fleets: dict[str, str | None]) -> dict[str, tuple[Rule, ...]]:
        """Component → the rules that apply to it, for each of ``fleets``' components some rule applies to."""
        candidates = self.candidates(asset_id)
        return {cid: found for cid, fleet in fleets.items()
                if (found := tuple(r for r in candidates if r.applies(asset_id, cid, fleet)))}


def _rule(row: Any) -> Rule:
    return Rule(row.id, row.asset_id, row.component, row.fleet, row.kind, row.condition, row.hysteresis,
                row.created_at)


def read_config(conn: Connection | Session, tenant: str) -> TenantConfig:
    generation = conn.execute(select(_CONFIGS.c.generation).where(_CONFIGS.c.tenant == tenant)).scalar()
    rules = conn.execute(select(_RULES).where(_RULES.c.tenant == tenant, _RULES.c.enabled == true())
                         .order_by(_RULES.c.created_at, _RULES.c.id)).all()
    hooks = conn.execute(select(_WEBHOOKS.c.id, _WEBHOOKS.c.events).where(_WEBHOOKS.c.tenant == tenant)
                         .order_by(_WEBHOOKS.c.created_at, _WEBHOOKS.c.id)).all()
    return TenantConfig(int(generation or 0), tuple(_rule(r) for r in rules),
                        tuple((h.id, frozenset(h.events)) for h in hooks))


class Lru:
    """A small thread-safe LRU map.

    Written out on the standard library's ``OrderedDict`` rather than taken from a library:
    ``functools.lru_cache`` caches a function's results and cannot drop one key, which every
    rule, webhook or fleet change needs (:func:`forget` and the writers below); cachetools'
    ``LRUCache`` is not a dependency and is not thread-safe either, so it would still need this lock.
    """

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._lock = threading.Lock()
        self._items: OrderedDict[str, Any] = OrderedDict()

    def get(self, key: str) -> Any:
        with self._lock:
            item = self._items.get(key)
            if item is not None:
                self._items.move_to_end(key)
            return item

    def put(self, key: str, value: Any) -> None:
        with self._lock:
            self._items[key] = value
            self._items.move_to_end(key)
            while len(self._items) > self.capacity:
                self._items.popitem(last=False)

    def drop(self, key: str) -> None:
        with self._lock:
            self._items.pop(key, None)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


#: tenant → TenantConfig; asset → {component: fleet}; asset → (version, its open alerts)
TENANTS, FLEETS, OPEN = Lru(1024), Lru(4096), Lru(4096)
_FLEET_QUERY = select(_COMPONENTS.c.id, _COMPONENTS.c.fleet).where(_COMPONENTS.c.asset_id == bindparam("b_asset"))


def tenant_config(conn: Connection, tenant: str) -> TenantConfig:
    """The tenant's rules and webhooks: this process's cached copy, else read on ``conn`` and cached."""
    config: TenantConfig | None = TENANTS.get(tenant)
    if config is None:
        config = read_config(conn, tenant)
        TENANTS.put(tenant, config)
    return config


def component_fleets(conn: Connection, asset_id: str) -> dict[str, str | None]:
    """The asset's components and their fleets (cached: a component's fleet is set at creation)."""
    fleets = FLEETS.get(asset_id)
    if fleets is None:
        fleets = {r.id: r.fleet for r in conn.execute(_FLEET_QUERY, {"b_asset": asset_id})}
        FLEETS.put(asset_id, fleets)
    return fleets


def forget(tenant: str, asset_id: str) -> None:
    """After a lost or failed write, or a rebuild: read the tenant's rules and the asset's open
    alerts again at the next use."""
    TENANTS.drop(tenant)
    OPEN.drop(asset_id)


def clear_caches() -> None:
    for cache in (TENANTS, OPEN, FLEETS):
        cache.clear()


def bump_generation(session: Session, tenant: str) -> None:
    """Mark the tenant's rules or webhooks changed (in the caller's transaction)."""
    done = cast(CursorResult[Any], session.execute(update(AlertConfig).where(AlertConfig.tenant == tenant)
                                                   .values(generation=AlertConfig.generation + 1)
                                                   .execution_options(synchronize_session=False))).rowcount
    if done == 0:
        session.add(AlertConfig(tenant=tenant, generation=1))
    TENANTS.drop(tenant)


def _lock_rules(session: Session, tenant: str) -> None:
    """Hold the tenant's rule count until the caller's commit (SQLite: its write turn already does)."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(text("SELECT pg_advisory_xact_lock(hashtextextended(:key, 0))"),
                        {"key": f"resonance-alert-rules:{tenant}"})


def _check_rule_limits(session: Session, tenant: str, asset_id: str | None) -> None:
    """Invalid (422 naming the limit) when one more rule would pass ``ALERT_RULES_PER_TENANT``, or
    bring the rules that may apply to an asset past ``ALERT_RULES_PER_ASSET``.

    The rules that may apply to an asset are its own and every rule for all assets or for a
    fleet (whatever fleet its components are in, now or later). Run under :func:`_lock_rules`.
    """
    settings = get_settings()
    per_asset, per_tenant = settings.alert_rules_per_asset, settings.alert_rules_per_tenant
    mine = _RULES.c.tenant == tenant
    total = int(session.execute(select(func.count()).where(mine)).scalar() or 0)
    if total + 1 > per_tenant:
        raise Invalid.at([], f"tenant {tenant!r} has {total:,} alert rules; the limit (ALERT_RULES_PER_TENANT) "
                             f"is {per_tenant:,}")
    shared = int(session.execute(select(func.count()).where(mine, _RULES.c.asset_id.is_(None))).scalar() or 0)
    if asset_id is not None:
        own = int(session.execute(select(func.count()).where(_RULES.c.asset_id == asset_id)).scalar() or 0)
        if own + shared + 1 > per_asset:
            raise Invalid.at(["asset_id"], f"asset {asset_id!r} has {own + shared:,} alert rules that may apply to "
                                           f"it ({own:,} of its own, {shared:,} for all assets or a fleet); the "
                                           f"limit (ALERT_RULES_PER_ASSET) is {per_asset:,}")
        return
    per = (select(func.count().label("n")).where(mine, _RULES.c.asset_id.is_not(None))
           .group_by(_RULES.c.asset_id).subquery())
    most = int(session.execute(select(func.coalesce(func.max(per.c.n), 0))).scalar() or 0)
    if most + shared + 1 > per_asset:
        raise Invalid.at([], f"a rule for all assets or a fleet may apply to every asset, and one asset already has "
                             f"{most + shared:,} alert rules that may apply to it ({most:,} of its own, {shared:,} "
                             f"for all assets or a fleet); the limit (ALERT_RULES_PER_ASSET) is {per_asset:,}")


def create_rule(session: Session, tenant: str, body: AlertRuleIn) -> AlertRule:
    """Store a new rule, within the limits on rules per asset and per tenant (checked under the
    tenant's lock, so creations racing for the last place cannot both get it)."""
    if body.asset_id is not None:
        asset = tenant_row(session, Asset, tenant, body.asset_id)
        if asset is None:
            raise Invalid.at(["asset_id"], f"asset {body.asset_id!r} does not exist")
        if body.component is not None and body.component not in {c.id for c in asset.components}:
            raise Invalid.at(["component"], f"asset {body.asset_id!r} has no component {body.component!r}")
    condition = body.condition.model_dump(exclude_none=True)
    row = AlertRule(id=str(uuid.uuid4()), tenant=tenant, asset_id=body.asset_id, component=body.component,
                    fleet=body.fleet, kind=body.condition.kind, condition=condition, hysteresis=body.hysteresis,
                    created_at=utcnow())
    with sqlite_write_turn(session):
        try:
            _lock_rules(session, tenant)
            _check_rule_limits(session, tenant, body.asset_id)
        except Invalid:
            session.rollback()  # releases the lock
            raise
        session.add(row)
        bump_generation(session, tenant)
        session.commit()
    TENANTS.drop(tenant)
    return row


def change_rule(session: Session, tenant: str, rule_id: str, body: AlertRuleChange) -> AlertRule:
    """Change a rule's condition, hysteresis or whether it is enabled; from each component's next
    measurement on it decides with them (an open alert clears there if the new condition lets it).

    Disabling a rule clears each alert it holds open at once (an event with ``seq`` 0, as a
    deletion does); a disabled rule decides nothing until it is enabled again."""
    row = get_rule(session, tenant, rule_id)
    disabling = body.enabled is False and row.enabled
    cleared: list[dict[str, Any]] = []
    touched: set[str] = set()
    with sqlite_write_turn(session):
        if disabling:
            cleared, touched = _clear_open(session, tenant, rule_id, {"rule_disabled": True})
        if body.condition is not None:
            row.kind, row.condition = body.condition.kind, body.condition.model_dump(exclude_none=True)
        if body.hysteresis is not None:
            row.hysteresis = body.hysteresis
        if body.enabled is not None:
            row.enabled = body.enabled
        bump_generation(session, tenant)
        session.commit()
    for a in touched:
        OPEN.drop(a)
    TENANTS.drop(tenant)
    if cleared:
        delivery_bell.ring()
    return row


def get_rule(session: Session, tenant: str, rule_id: str) -> AlertRule:
    """The tenant's alert rule, or NotFound (another tenant's id is not found either)."""
    row = tenant_row(session, AlertRule, tenant, rule_id)
    if row is None:
        raise NotFound(f"alert rule {rule_id!r} does not exist")
    return row


def list_rules(session: Session, tenant: str, limit: int, offset: int) -> tuple[list[AlertRule], int]:
    where = AlertRule.tenant == tenant
    total = session.scalar(select(func.count()).select_from(AlertRule).where(where))
    rows = session.scalars(select(AlertRule).where(where).order_by(AlertRule.created_at, AlertRule.id)
                           .limit(limit).offset(offset)).all()
    return list(rows), int(total or 0)


def event_row(tenant: str, rule_id: str, asset_id: str, component: str, seq: int, kind: str, cycles: float,
              evidence: dict[str, Any], at: datetime) -> dict[str, Any]:
    """A new ``alert_events`` row, every column given."""
    return {"id": str(uuid.uuid4()), "tenant": tenant, "rule_id": rule_id, "asset_id": asset_id,
            "component_id": component, "seq": seq, "type": kind, "cycles": float(cycles), "evidence": evidence,
            "created_at": at, "superseded_at": None, "acknowledged_at": None, "acknowledged_by": None,
            "acknowledgement_note": None}


def _clear_open(session: Session, tenant: str, rule_id: str,
                evidence: dict[str, Any]) -> tuple[list[dict[str, Any]], set[str]]:
    """Insert a ``cleared`` event (``seq`` 0, ``evidence`` its values) for each alert the rule holds
    open, in the caller's transaction; (the events, the assets the rule has events on)."""
    config = read_config(session, tenant)
    events = session.execute(select(_EVENTS.c.asset_id, _EVENTS.c.component_id, _EVENTS.c.type, _EVENTS.c.cycles)
                             .where(_EVENTS.c.rule_id == rule_id, _EVENTS.c.superseded_at.is_(None))
                             .order_by(_EVENTS.c.position)).all()
    last: dict[tuple[str, str], Any] = {}
    for e in events:
        last[(e.asset_id, e.component_id)] = e
    now = utcnow()
    cleared = [event_row(tenant, rule_id, a, c, 0, "cleared", e.cycles, dict(evidence), now)
               for (a, c), e in last.items() if e.type == "raised"]
    if cleared:
        insert_events(session.get_bind().dialect, driver_cursor(session.connection()), cleared, config.webhooks, now)
    return cleared, {a for a, _ in last}


def delete_rule(session: Session, tenant: str, rule_id: str) -> None:
    """Delete a rule; each alert it holds open is cleared (an event with ``seq`` 0)."""
    row = get_rule(session, tenant, rule_id)
    with sqlite_write_turn(session):
        cleared, touched = _clear_open(session, tenant, rule_id, {"rule_deleted": True})
        session.delete(row)
        bump_generation(session, tenant)
        session.commit()
    for a in touched:
        OPEN.drop(a)
    TENANTS.drop(tenant)
    if cleared:
        delivery_bell.ring()


def rule_public(row: AlertRule) -> AlertRulePublic:
    """The rule as the API answers it."""
    return AlertRulePublic(id=row.id, asset_id=row.asset_id, component=row.component, fleet=row.fleet,
                           condition=row.condition, hysteresis=row.hysteresis, created_at=row.created_at,
                           enabled=bool(row.enabled))
