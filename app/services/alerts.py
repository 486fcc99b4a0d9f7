"""Alert rules evaluated on every applied measurement, and the events they raise (docs/alerts.md).

Evaluation runs in the compute phase of a measurement (app.services.measurements), on the
state that measurement produced, and its events (with one outbox row per subscribed webhook
per event) are written by the same transaction as the measurement. Nothing is read for an
asset on the hot path when this process already holds:

* the tenant's rules and webhooks (:class:`TenantConfig`), cached per process at the
  tenant's *generation* (``alert_configs``), which every rule or webhook change bumps; the
  write checks the generation in its transaction, so a worker that evaluated with stale
  rules loses its write and recomputes;
* for an asset some rule applies to, its open alerts at the asset version it computes from
  (derived from the stored events: the last live event per rule and component is
  ``raised``), cached after each write of this process.

A rebuild (replay, retraction, correction) re-derives the events of what it rebuilt
(:class:`Deriver`): events that it derives again keep their rows and ids, events it no longer
derives are marked ``superseded_at``, new ones are inserted (and delivered).
"""

from __future__ import annotations

import heapq
import math
import re
import threading
import uuid
from collections import OrderedDict
from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import datetime
from functools import cached_property, lru_cache
from typing import Any, cast

import numpy as np
from sqlalchemy import bindparam, func, insert, select, text, update
from sqlalchemy.engine import Connection, CursorResult, Dialect, Engine
from sqlalchemy.orm import Session

from app.config import get_settings
from app.db.driver import DriverStatement, insert_all_columns
from app.db.models import (
    AlertConfig,
    AlertEvent,
    AlertRule,
    Asset,
    Component,
    Webhook,
    WebhookDelivery,
    table_of,
    utcnow,
)
from app.db.session import sqlite_write_turn
from app.estimation import Estimator
from app.estimation.stats import weighted_quantiles
from app.observability import ALERT_EVENTS
from app.schemas.alerts import AlertRuleChange, AlertRuleIn
from app.services import delivery_bell
from app.services.errors import Conflict, Invalid, NotFound

_CONFIGS, _RULES, _EVENTS = table_of(AlertConfig), table_of(AlertRule), table_of(AlertEvent)
_WEBHOOKS, _DELIVERIES, _COMPONENTS = table_of(Webhook), table_of(WebhookDelivery), table_of(Component)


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
        """Whether measurements decide it (a ``rebuilt`` rule is raised by rebuilds themselves)."""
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


def _rule(row: Any) -> Rule:
    return Rule(row.id, row.asset_id, row.component, row.fleet, row.kind, row.condition, row.hysteresis,
                row.created_at)


def read_config(conn: Connection | Session, tenant: str) -> TenantConfig:
    generation = conn.execute(select(_CONFIGS.c.generation).where(_CONFIGS.c.tenant == tenant)).scalar()
    rules = conn.execute(select(_RULES).where(_RULES.c.tenant == tenant)
                         .order_by(_RULES.c.created_at, _RULES.c.id)).all()
    hooks = conn.execute(select(_WEBHOOKS.c.id, _WEBHOOKS.c.events).where(_WEBHOOKS.c.tenant == tenant)
                         .order_by(_WEBHOOKS.c.created_at, _WEBHOOKS.c.id)).all()
    return TenantConfig(int(generation or 0), tuple(_rule(r) for r in rules),
                        tuple((h.id, frozenset(h.events)) for h in hooks))


class _Lru:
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


#: tenant → TenantConfig; asset → (version, open alerts); asset → {component: fleet}
_TENANTS, _OPEN, _FLEETS = _Lru(1024), _Lru(4096), _Lru(4096)


def clear_caches() -> None:
    for cache in (_TENANTS, _OPEN, _FLEETS):
        cache.clear()


# --- evaluation -----------------------------------------------------------------------------

def _json_number(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def failure_probabilities(times: np.ndarray, weights: np.ndarray, horizons: list[float]) -> list[float]:
    """P(T ≤ h) for each of ``horizons``, of the weighted sample (``times``, ``weights``): one sort."""
    order = np.argsort(times, kind="stable")
    within = np.concatenate(([0.0], np.cumsum(weights[order])))
    return [float(p) for p in within[np.searchsorted(times[order], horizons, side="right")]]


class _Values:
    """What the rules of one component read of one state, each computed once and only when asked.

    The RUL distribution is computed once, and the probabilities and quantiles of all the
    component's rules from it together (one sort each kind), so a reading under R rules on N
    particles costs O(N log N + R log N), not R sorts.
    """

    def __init__(self, est: Estimator, state: dict[str, Any], treatment: str, rules: Iterable[Rule] = ()) -> None:
        self.est, self.state, self.treatment = est, state, treatment
        self._rul: tuple[np.ndarray, np.ndarray] | None = None
        rules = list(rules)
        self._horizons = sorted({float(r.condition["failure_probability"]["horizon_cycles"])
                                 for r in rules if r.kind == "failure_probability"})
        self._levels = sorted({float(r.condition["rul_quantile"]["q"]) for r in rules if r.kind == "rul_quantile"})
        self._probabilities: dict[float, float] = {}
        self._quantiles: dict[float, float] = {}

    def rul(self) -> tuple[np.ndarray, np.ndarray]:
        if self._rul is None:
            dist = self.est.rul_distribution()
            self._rul = (dist.times, dist.weights)
        return self._rul

    def failure_probability(self, horizon: float) -> float:
        """P(RUL ≤ ``horizon``): the weight of the particles failing within it."""
        horizon = float(horizon)
        if horizon not in self._probabilities:
            times, weights = self.rul()
            horizons = sorted({*self._horizons, horizon})
            self._probabilities.update(zip(horizons, failure_probabilities(times, weights, horizons), strict=True))
        return self._probabilities[horizon]

    def rul_quantile(self, q: float) -> float:
        """The ``q`` quantile of the RUL (app.estimation.stats.weighted_quantiles)."""
        q = float(q)
        if q not in self._quantiles:
            times, weights = self.rul()
            levels = sorted({*self._levels, q})
            self._quantiles.update(zip(levels, weighted_quantiles(times, weights, levels).tolist(), strict=True))
        return self._quantiles[q]


def decide(rule: Rule, values: _Values, is_open: bool) -> tuple[str | None, dict[str, Any]]:
    """(``raised``, ``cleared`` or None, the values that decided it) for ``rule`` on one state."""
    cond, h = rule.condition, rule.hysteresis
    if rule.kind == "engine_event":
        what = cond["engine_event"]
        happened = bool(values.state.get("degenerate")) if what == "degenerate" else values.treatment == what
        evidence = {"engine_event": what, "happened": happened, "treatment": values.treatment,
                    "degenerate": bool(values.state.get("degenerate"))}
        if not is_open:
            return ("raised" if happened else None), evidence
        return (None if happened else "cleared"), evidence
    if rule.kind == "failure_probability":
        horizon, level = cond["failure_probability"]["horizon_cycles"], cond["failure_probability"]["at_least"]
        value = values.failure_probability(horizon)
        evidence = {"failure_probability": value, "horizon_cycles": horizon, "at_least": level}
        rises, falls = value >= level, value < level * (1 - h)
    elif rule.kind == "rul_quantile":
        q, level = cond["rul_quantile"]["q"], cond["rul_quantile"]["at_most"]
        value = values.rul_quantile(q)
        evidence = {"rul_quantile": _json_number(value), "q": q, "at_most": level}
        rises, falls = value <= level, value > level * (1 + h)
    elif rule.kind == "crack_mean_m":
        level = cond["crack_mean_m"]["at_least"]
        value = float(values.state["crack_m"]["mean"])
        evidence = {"crack_mean_m": value, "at_least": level}
        rises, falls = value >= level, value < level * (1 - h)
    else:  # pragma: no cover - rules are validated when created
        return None, {}
    evidence["hysteresis"] = h
    if not is_open:
        return ("raised" if rises else None), evidence
    return ("cleared" if falls else None), evidence


def _event_row(tenant: str, rule_id: str, asset_id: str, component: str, seq: int, kind: str, cycles: float,
               evidence: dict[str, Any], at: datetime) -> dict[str, Any]:
    return {"id": str(uuid.uuid4()), "tenant": tenant, "rule_id": rule_id, "asset_id": asset_id,
            "component_id": component, "seq": seq, "type": kind, "cycles": float(cycles), "evidence": evidence,
            "created_at": at, "superseded_at": None, "acknowledged_at": None, "acknowledged_by": None,
            "acknowledgement_note": None}


def _delivery_rows(config: TenantConfig, events: Iterable[dict[str, Any]], at: datetime) -> list[dict[str, Any]]:
    return [{"webhook_id": hook, "event_id": e["id"], "status": "pending", "attempts": 0, "created_at": at,
             "next_attempt_at": at, "claimed_until": None, "claim": None, "last_attempt_at": None,
             "last_status": None, "last_error": None, "delivered_at": None}
            for e in events for hook, kinds in config.webhooks if e["type"] in kinds]


def _open_from_events(rows: Iterable[Any]) -> set[tuple[str, str]]:
    """The (rule, component) pairs whose last live event (in ``rows``' order) is ``raised``."""
    last: dict[tuple[str, str], str] = {}
    for r in rows:
        last[(r.rule_id, r.component_id)] = r.type
    return {key for key, kind in last.items() if kind == "raised"}


_OPEN_QUERY = (select(_EVENTS.c.rule_id, _EVENTS.c.component_id, _EVENTS.c.type)
               .where(_EVENTS.c.asset_id == bindparam("b_asset"), _EVENTS.c.superseded_at.is_(None))
               .order_by(_EVENTS.c.position))
_FLEET_QUERY = select(_COMPONENTS.c.id, _COMPONENTS.c.fleet).where(_COMPONENTS.c.asset_id == bindparam("b_asset"))


@dataclass
class AlertContext:
    """One measurement request's view of the alert rules: evaluated in compute, written with it."""

    tenant: str
    asset_id: str
    config: TenantConfig
    #: component → the rules that apply to it (absent: none)
    rules: dict[str, tuple[Rule, ...]]
    open: set[tuple[str, str]]
    events: list[dict[str, Any]] = field(default_factory=list)

    def evaluate(self, component: str, est: Estimator, state: dict[str, Any], treatment: str, seq: int,
                 cycles: float, at: datetime) -> None:
        rules = self.rules.get(component)
        if not rules:
            return
        values = _Values(est, state, treatment, rules)
        for rule in rules:
            if rule.created_at > at or not rule.derivable:
                continue
            key = (rule.id, component)
            kind, evidence = decide(rule, values, key in self.open)
            if kind is None:
                continue
            (self.open.add if kind == "raised" else self.open.discard)(key)
            self.events.append(_event_row(self.tenant, rule.id, self.asset_id, component, seq, kind, cycles,
                                          evidence, at))

    def prepare(self, dialect: Dialect) -> AlertWrites:
        sql = _statements(dialect)
        at = self.events[0]["created_at"] if self.events else utcnow()
        return AlertWrites(dialect, self.config.generation,
                           sql.generation.parameters({"b_tenant": self.tenant}),
                           [sql.insert_event.parameters(e) for e in self.events],
                           [sql.insert_delivery.parameters(d) for d in _delivery_rows(self.config, self.events, at)])


def context(engine: Engine, conn: Connection | None, tenant: str, asset_id: str, version: int,
            components: Iterable[str]) -> AlertContext:
    """The alert view of a measurement request on ``asset_id`` at ``version``.

    Reads nothing when this process holds the tenant's rules and (for an asset some rule
    applies to) its open alerts at ``version``; otherwise reads them on ``conn`` (the request's
    read transaction) or a short connection of its own.
    """
    config: TenantConfig | None = _TENANTS.get(tenant)
    own = None
    try:
        if config is None:
            own = own or (conn if conn is not None else engine.connect())
            config = read_config(own, tenant)
            _TENANTS.put(tenant, config)
        if not config.rules:
            return AlertContext(tenant, asset_id, config, {}, set())
        fleets: dict[str, str | None] = {}
        if config.by_fleet:
            fleets = _FLEETS.get(asset_id)
            if fleets is None:
                own = own or (conn if conn is not None else engine.connect())
                fleets = {r.id: r.fleet for r in own.execute(_FLEET_QUERY, {"b_asset": asset_id})}
                _FLEETS.put(asset_id, fleets)
        candidates = config.candidates(asset_id)
        rules = {cid: found for cid in components
                 if (found := tuple(r for r in candidates if r.applies(asset_id, cid, fleets.get(cid))))}
        if not rules:
            return AlertContext(tenant, asset_id, config, {}, set())
        cached = _OPEN.get(asset_id)
        if cached is not None and cached[0] == version:
            open_now = set(cached[1])
        else:
            own = own or (conn if conn is not None else engine.connect())
            open_now = _open_from_events(own.execute(_OPEN_QUERY, {"b_asset": asset_id}))
        return AlertContext(tenant, asset_id, config, rules, open_now)
    finally:
        if own is not None and own is not conn:
            own.close()


def committed(ctx: AlertContext | None, version: int) -> None:
    """After the request's write committed at ``version``: its open alerts are the asset's there."""
    if ctx is None:
        return
    if ctx.rules:
        _OPEN.put(ctx.asset_id, (version, frozenset(ctx.open)))
    if ctx.events:
        for e in ctx.events:
            ALERT_EVENTS.labels(e["type"]).inc()
        wake_delivery()


def wake_delivery() -> None:
    """Tell this process's delivery thread that outbox rows were written."""
    delivery_bell.ring()


def forget(tenant: str, asset_id: str) -> None:
    """After a lost or failed write: read the tenant's rules and the asset's alerts again."""
    _TENANTS.drop(tenant)
    _OPEN.drop(asset_id)


@dataclass(frozen=True)
class _Statements:
    generation: DriverStatement
    insert_event: DriverStatement
    insert_delivery: DriverStatement


@lru_cache(maxsize=16)
def _statements(dialect: Dialect) -> _Statements:
    return _Statements(
        generation=DriverStatement(select(_CONFIGS.c.generation).where(_CONFIGS.c.tenant == bindparam("b_tenant")),
                                   dialect),
        insert_event=DriverStatement(insert_all_columns(_EVENTS), dialect),
        insert_delivery=DriverStatement(insert_all_columns(_DELIVERIES), dialect),
    )


@dataclass(frozen=True)
class AlertWrites:
    """The alert part of a measurement's write phase, as driver parameters."""

    dialect: Dialect
    generation: int
    check: tuple | dict
    events: list[tuple | dict]
    deliveries: list[tuple | dict]

    def current(self, cursor: Any) -> bool:
        """Whether the tenant's rules are still those evaluated (read in the write's transaction)."""
        sql = _statements(self.dialect)
        cursor.execute(sql.generation.sql, self.check)
        row = cursor.fetchone()
        return int(row[0] if row else 0) == self.generation

    def write(self, cursor: Any) -> None:
        sql = _statements(self.dialect)
        sql.insert_event.run_many(cursor, self.events)
        sql.insert_delivery.run_many(cursor, self.deliveries)


# --- rebuilds ------------------------------------------------------------------------------

class Deriver:
    """The events of a rebuilt range, derived again as the rebuild applies each measurement.

    ``components`` are the rebuilt components; ``from_seq`` the first measurement whose events
    are derived again (those before it stand, and give the open alerts to start from).
    """

    def __init__(self, session: Session, tenant: str, asset_id: str, components: dict[str, str | None],
                 from_seq: int) -> None:
        self.session, self.tenant, self.asset_id, self.from_seq = session, tenant, asset_id, from_seq
        self.config = read_config(session, tenant)
        candidates = self.config.candidates(asset_id)
        self.rules = {cid: tuple(r for r in candidates if r.applies(asset_id, cid, fleet))
                      for cid, fleet in components.items()}
        self.components = list(components)
        self.active = any(self.rules.values())
        before = session.execute(
            select(_EVENTS.c.rule_id, _EVENTS.c.component_id, _EVENTS.c.type)
            .where(_EVENTS.c.asset_id == asset_id, _EVENTS.c.component_id.in_(self.components),
                   _EVENTS.c.superseded_at.is_(None), _EVENTS.c.seq < from_seq)
            .order_by(_EVENTS.c.position)).all() if self.active else []
        self.ctx = AlertContext(tenant, asset_id, self.config, {c: r for c, r in self.rules.items() if r},
                                _open_from_events(before))
        self.last: dict[str, tuple[int, float]] = {}

    def observe(self, component: str, est: Estimator, state: dict[str, Any], treatment: str, seq: int,
                cycles: float, received_at: datetime) -> None:
        self.last[component] = (seq, cycles)
        if self.active:
            self.ctx.evaluate(component, est, state, treatment, seq, cycles, received_at)

    def write(self) -> list[str]:
        """Supersede the stored events no longer derived, insert the new ones; the new ones' ids."""
        if not self.active:
            return []
        now = utcnow()
        derivable = {r.id for rules in self.rules.values() for r in rules if r.derivable}
        stored = self.session.execute(
            select(_EVENTS.c.position, _EVENTS.c.rule_id, _EVENTS.c.component_id, _EVENTS.c.seq, _EVENTS.c.type)
            .where(_EVENTS.c.asset_id == self.asset_id, _EVENTS.c.component_id.in_(self.components),
                   _EVENTS.c.superseded_at.is_(None), _EVENTS.c.seq >= self.from_seq)).all()
        stored = [r for r in stored if r.rule_id in derivable]
        derived = {(e["rule_id"], e["component_id"], e["seq"], e["type"]): e for e in self.ctx.events}
        kept = {(r.rule_id, r.component_id, r.seq, r.type) for r in stored}
        gone = [r.position for r in stored if (r.rule_id, r.component_id, r.seq, r.type) not in derived]
        if gone:
            self.session.execute(update(AlertEvent).where(AlertEvent.position.in_(gone))
                                 .values(superseded_at=now).execution_options(synchronize_session=False))
        new = [{**e, "created_at": now} for key, e in derived.items() if key not in kept]
        new += self._rebuilt(now)
        if new:
            self.session.execute(insert(AlertEvent), new)
            deliveries = _delivery_rows(self.config, new, now)
            if deliveries:
                self.session.execute(insert(WebhookDelivery), deliveries)
            for e in new:
                ALERT_EVENTS.labels(e["type"]).inc()
        return [e["id"] for e in new]

    def _rebuilt(self, now: datetime) -> list[dict[str, Any]]:
        """``rebuilt`` rules: raised on each rebuilt component (unless already open)."""
        rows = []
        for cid in self.components:
            for rule in self.rules.get(cid, ()):
                if rule.derivable or (rule.id, cid) in self.ctx.open:
                    continue
                seq, cycles = self.last.get(cid, (0, 0.0))
                rows.append(_event_row(self.tenant, rule.id, self.asset_id, cid, seq, "raised", cycles,
                                       {"engine_event": "rebuilt", "happened": True}, now))
        return rows


# --- rules ---------------------------------------------------------------------------------

def bump_generation(session: Session, tenant: str) -> None:
    """Mark the tenant's rules or webhooks changed (in the caller's transaction)."""
    done = cast(CursorResult[Any], session.execute(update(AlertConfig).where(AlertConfig.tenant == tenant)
                                                   .values(generation=AlertConfig.generation + 1)
                                                   .execution_options(synchronize_session=False))).rowcount
    if done == 0:
        session.add(AlertConfig(tenant=tenant, generation=1))
    _TENANTS.drop(tenant)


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
        asset = session.get(Asset, body.asset_id)
        if asset is None or asset.tenant != tenant:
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
    _TENANTS.drop(tenant)
    return row


def change_rule(session: Session, tenant: str, rule_id: str, body: AlertRuleChange) -> AlertRule:
    """Change a rule's condition or hysteresis; from each component's next measurement on it
    decides with them (an open alert clears there if the new condition lets it)."""
    row = get_rule(session, tenant, rule_id)
    with sqlite_write_turn(session):
        if body.condition is not None:
            row.kind, row.condition = body.condition.kind, body.condition.model_dump(exclude_none=True)
        if body.hysteresis is not None:
            row.hysteresis = body.hysteresis
        bump_generation(session, tenant)
        session.commit()
    _TENANTS.drop(tenant)
    return row


def get_rule(session: Session, tenant: str, rule_id: str) -> AlertRule:
    row = session.get(AlertRule, rule_id)
    if row is None or row.tenant != tenant:
        raise NotFound(f"alert rule {rule_id!r} does not exist")
    return row


def list_rules(session: Session, tenant: str, limit: int, offset: int) -> tuple[list[AlertRule], int]:
    where = AlertRule.tenant == tenant
    total = session.scalar(select(func.count()).select_from(AlertRule).where(where))
    rows = session.scalars(select(AlertRule).where(where).order_by(AlertRule.created_at, AlertRule.id)
                           .limit(limit).offset(offset)).all()
    return list(rows), int(total or 0)


def delete_rule(session: Session, tenant: str, rule_id: str) -> None:
    """Delete a rule; each alert it holds open is cleared (an event with ``seq`` 0)."""
    row = get_rule(session, tenant, rule_id)
    config = read_config(session, tenant)
    events = session.execute(select(_EVENTS.c.asset_id, _EVENTS.c.component_id, _EVENTS.c.type, _EVENTS.c.cycles)
                             .where(_EVENTS.c.rule_id == rule_id, _EVENTS.c.superseded_at.is_(None))
                             .order_by(_EVENTS.c.position)).all()
    last: dict[tuple[str, str], Any] = {}
    for e in events:
        last[(e.asset_id, e.component_id)] = e
    now = utcnow()
    cleared = [_event_row(tenant, rule_id, a, c, 0, "cleared", e.cycles, {"rule_deleted": True}, now)
               for (a, c), e in last.items() if e.type == "raised"]
    with sqlite_write_turn(session):
        if cleared:
            session.execute(insert(AlertEvent), cleared)
            deliveries = _delivery_rows(config, cleared, now)
            if deliveries:
                session.execute(insert(WebhookDelivery), deliveries)
        session.delete(row)
        bump_generation(session, tenant)
        session.commit()
    for a, _ in last:
        _OPEN.drop(a)
    _TENANTS.drop(tenant)
    if cleared:
        wake_delivery()


# --- the feed --------------------------------------------------------------------------------

#: An event id as the feed's ``after``: the feed reads on after that event.
_EVENT_ID = re.compile(r"^[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}$")


def parse_cursor(session: Session, tenant: str, after: str | None) -> int:
    """The feed position ``after`` names: a position (digits), an event id of the tenant's, or the start.

    An event id the tenant has no event of is a 404, as reading that event would be.
    """
    if after is None or after == "":
        return 0
    if after.isdigit() and len(after) <= 18:
        return int(after)
    if _EVENT_ID.match(after):
        position = session.scalar(select(AlertEvent.position)
                                  .where(AlertEvent.tenant == tenant, AlertEvent.id == after))
        if position is not None:
            return int(position)
        raise NotFound(f"no event of this feed has the id {after} (after=)")
    raise Invalid.at(["query", "after"], "not a cursor of this feed: a position (digits) or an event id")


def list_events(session: Session, tenant: str, after: str | None, asset: str | None, kind: str | None,
                limit: int) -> tuple[list[AlertEvent], str, bool]:
    """One page of the feed after ``after``: its events, the cursor to read on from, and whether more wait.

    The cursor is the last event's position, or where the page started when it is empty, so a
    reader that polls with it never reads an event twice nor skips one committed in order.
    """
    start = parse_cursor(session, tenant, after)
    query = select(AlertEvent).where(AlertEvent.tenant == tenant, AlertEvent.position > start)
    if asset is not None:
        query = query.where(AlertEvent.asset_id == asset)
    if kind is not None:
        query = query.where(AlertEvent.type == kind)
    rows = list(session.scalars(query.order_by(AlertEvent.position).limit(limit + 1)).all())
    more = len(rows) > limit
    rows = rows[:limit]
    return rows, str(rows[-1].position if rows else start), more


def open_alerts(session: Session, tenant: str, asset: str | None = None) -> list[AlertEvent]:
    """The raised events still open (their rule's last live event on the component), oldest first."""
    query = select(AlertEvent).where(AlertEvent.tenant == tenant, AlertEvent.superseded_at.is_(None))
    if asset is not None:
        query = query.where(AlertEvent.asset_id == asset)
    last: dict[tuple[str, str, str], AlertEvent] = {}
    for e in session.scalars(query.order_by(AlertEvent.position)):
        last[(e.rule_id, e.asset_id, e.component_id)] = e
    return [e for e in last.values() if e.type == "raised"]


def event_public(e: AlertEvent) -> dict[str, Any]:
    acknowledged = None if e.acknowledged_at is None else {
        "at": e.acknowledged_at, "by": e.acknowledged_by, "note": e.acknowledgement_note}
    return {"id": e.id, "position": e.position, "type": e.type, "rule": e.rule_id, "asset": e.asset_id,
            "component": e.component_id, "seq": e.seq, "cycles": e.cycles, "values": e.evidence,
            "time": e.created_at, "superseded_at": e.superseded_at, "acknowledged": acknowledged}


def acknowledge(session: Session, tenant: str, key_name: str, event_id: str, note: str | None) -> AlertEvent:
    """Acknowledge the open alert ``event_id`` raised; the first acknowledgement stands.

    404 for an id that is no event of the tenant's, 409 for an event that raised no alert that
    is open now (a cleared event, or an alert cleared or re-derived since).
    """
    with sqlite_write_turn(session):  # a measurement that clears it cannot come in between
        event = session.scalar(select(AlertEvent).where(AlertEvent.tenant == tenant, AlertEvent.id == event_id))
        if event is None:
            session.rollback()
            raise NotFound(f"event {event_id!r} not found")
        if not any(e.id == event_id for e in open_alerts(session, tenant, event.asset_id)):
            why = f"a {event.type} event" if event.type != "raised" else "cleared or derived again since"
            session.rollback()
            raise Conflict(f"event {event_id} raised no alert that is open now ({why})")
        if event.acknowledged_at is None:
            event.acknowledged_at, event.acknowledged_by, event.acknowledgement_note = utcnow(), key_name, note
        session.commit()
    return event
