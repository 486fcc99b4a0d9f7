"""Alert rules evaluated on the state every applied record produces: a participant of each change (docs/alerts.md).

:class:`Evaluator` decides each rule that applies to a component on one state, from the alerts
open before it, and makes the events. :class:`AlertParticipant` is the evaluation of a change
that appends records (a batch of readings): its events, with one outbox row per subscribed
webhook per event, are written by the change's transaction, under the check that the tenant's
rules are still the ones it evaluated. Nothing is read for an asset on that path when this
process already holds:

* the tenant's rules and webhooks (app.services.alert_rules, cached at the tenant's generation);
* for an asset some rule applies to, its open alerts at the asset version the change computes
  from (derived from the stored events: the last live event per rule and component is
  ``raised``), cached after each write of this process.

A rebuild evaluates with the same :class:`Evaluator` (app.services.alert_deriver).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sqlalchemy import bindparam, select
from sqlalchemy.engine import Connection, Dialect, Engine

from app.db.alert_writes import EventWrites, GenerationCheck, OutboxWrites
from app.db.asset_writes import Check, Write
from app.db.models import AlertEvent, table_of, utcnow
from app.estimation import Estimator
from app.estimation.stats import weighted_quantiles
from app.observability import ALERT_EVENTS
from app.services import alert_rules, delivery_bell
from app.services.alert_rules import Rule, TenantConfig, event_row
from app.services.participants import Step, detected_shift

_EVENTS = table_of(AlertEvent)


def _json_number(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def failure_probabilities(times: np.ndarray, weights: np.ndarray, horizons: list[float]) -> list[float]:
    """P(T ≤ h) for each of ``horizons``, of the weighted sample (``times``, ``weights``): one sort."""
    order = np.argsort(times, kind="stable")
    within = np.concatenate(([0.0], np.cumsum(weights[order])))
    return [float(p) for p in within[np.searchsorted(times[order], horizons, side="right")]]


class Values:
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


def decide(rule: Rule, values: Values, is_open: bool) -> tuple[str | None, dict[str, Any]]:
    """(``raised``, ``cleared`` or None, the values that decided it) for ``rule`` on one state."""
    cond, h = rule.condition, rule.hysteresis
    if rule.kind == "engine_event":
        what = cond["engine_event"]
        shift = detected_shift(values.state)
        if what == "rate_shift":
            happened = shift is not None
        elif what == "degenerate":
            happened = bool(values.state.get("degenerate"))
        else:
            happened = values.treatment == what
        evidence = {"engine_event": what, "happened": happened, "treatment": values.treatment,
                    "degenerate": bool(values.state.get("degenerate"))}
        if what == "rate_shift" and shift is not None:
            evidence["rate_shift"] = shift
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


def open_from_events(rows: Iterable[Any]) -> set[tuple[str, str]]:
    """The (rule, component) pairs whose last live event (in ``rows``' order) is ``raised``."""
    last: dict[tuple[str, str], str] = {}
    for r in rows:
        last[(r.rule_id, r.component_id)] = r.type
    return {key for key, kind in last.items() if kind == "raised"}


@dataclass
class Evaluator:
    """The rules of an asset's components decided on each state, from the alerts open before it."""

    tenant: str
    asset_id: str
    #: component → the rules that apply to it (absent: none)
    rules: dict[str, tuple[Rule, ...]]
    open: set[tuple[str, str]]
    events: list[dict[str, Any]] = field(default_factory=list)

    def evaluate(self, step: Step) -> None:
        rules = self.rules.get(step.component)
        if not rules:
            return
        if step.life_record is not None:
            if step.life_record == "renewal":
                self.renewed(step, rules)
            return
        values = Values(step.est, step.state, step.treatment, rules)
        for rule in rules:
            if rule.created_at > step.at or not rule.derivable:
                continue
            key = (rule.id, step.component)
            kind, evidence = decide(rule, values, key in self.open)
            if kind is None:
                continue
            (self.open.add if kind == "raised" else self.open.discard)(key)
            self.events.append(event_row(self.tenant, rule.id, self.asset_id, step.component, step.seq, kind,
                                         step.cycles, evidence, step.at))


    def renewed(self, step: Step, rules: tuple[Rule, ...]) -> None:
        """A renewal (SPEC §8.2) closes every alert open on the component, with an event of its own; the
        rules decide afresh on the new life's readings."""
        evidence = {"renewal": True, "life": int(step.state.get("life", 1)), "life_start_cycles": step.cycles}
        for rule in rules:
            key = (rule.id, step.component)
            if key in self.open:
                self.open.discard(key)
                self.events.append(event_row(self.tenant, rule.id, self.asset_id, step.component, step.seq,
                                             "cleared", step.cycles, evidence, step.at))


_OPEN_QUERY = (select(_EVENTS.c.rule_id, _EVENTS.c.component_id, _EVENTS.c.type)
               .where(_EVENTS.c.asset_id == bindparam("b_asset"), _EVENTS.c.superseded_at.is_(None))
               .order_by(_EVENTS.c.position))


@dataclass
class AlertParticipant:
    """The alert evaluation of a change that appends records, and its events and outbox rows."""

    config: TenantConfig
    evaluator: Evaluator
    _events: EventWrites | None = None
    _outbox: OutboxWrites | None = None

    @classmethod
    def open(cls, engine: Engine, conn: Connection | None, tenant: str, asset_id: str, version: int,
             components: Iterable[str]) -> AlertParticipant:
        """The evaluation of a change on ``asset_id`` at ``version``.

        Reads nothing when this process holds the tenant's rules and (for an asset some rule
        applies to) its open alerts at ``version``; otherwise reads them on ``conn`` (the
        change's read transaction) or a short connection of its own.
        """
        own: Connection | None = None

        def reader() -> Connection:
            nonlocal own
            if conn is not None:
                return conn
            if own is None:
                own = engine.connect()
            return own

        try:
            config = alert_rules.TENANTS.get(tenant) or alert_rules.tenant_config(reader(), tenant)
            rules: dict[str, tuple[Rule, ...]] = {}
            open_now: set[tuple[str, str]] = set()
            if config.rules:
                fleets: dict[str, str | None] = dict.fromkeys(components)
                if config.by_fleet:
                    fleets = alert_rules.FLEETS.get(asset_id) or alert_rules.component_fleets(reader(), asset_id)
                rules = config.applying(asset_id, fleets)
            if rules:
                cached = alert_rules.OPEN.get(asset_id)
                if cached is not None and cached[0] == version:
                    open_now = set(cached[1])
                else:
                    open_now = open_from_events(reader().execute(_OPEN_QUERY, {"b_asset": asset_id}))
            return cls(config, Evaluator(tenant, asset_id, rules, open_now))
        finally:
            if own is not None:
                own.close()

    def observe(self, step: Step) -> None:
        self.evaluator.evaluate(step)

    def checks(self, dialect: Dialect) -> list[Check]:
        return [GenerationCheck(dialect, self.evaluator.tenant, self.config.generation)]

    def writes(self, dialect: Dialect) -> list[Write]:
        events = self.evaluator.events
        if not events:
            return []
        self._events = EventWrites(dialect, self.evaluator.asset_id, events)
        self._outbox = OutboxWrites(dialect, self._events, self.config.webhooks, events[0]["created_at"] or utcnow())
        return [self._events, self._outbox]

    def committed(self, version: int) -> None:
        """After the change committed at ``version``: its open alerts are the asset's there."""
        if self.evaluator.rules:
            alert_rules.OPEN.put(self.evaluator.asset_id, (version, frozenset(self.evaluator.open)))
        for e in self._events.inserted if self._events is not None else ():
            ALERT_EVENTS.labels(e["type"]).inc()
        if self._outbox is not None and self._outbox.rows:
            delivery_bell.ring()

    def abandoned(self) -> None:
        alert_rules.forget(self.evaluator.tenant, self.evaluator.asset_id)
