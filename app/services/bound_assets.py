"""The assets bound to a system's units and their health, for the system page's drawing (docs/ui.md).

A component bound to a unit (``unit_id``) of its asset's system is shown on that unit's hexagon.
Its health is read from the figures the overview ranks by (:mod:`app.services.asset_figures`,
computed once per asset version and kept): its crack against its critical length and its RUL 5 %
quantile. A unit shows the worst of its components: ``critical`` from 80 % of the critical length
(as the overview's bar turns red), ``watch`` from 50 %, ``good`` below, ``uninspected`` for a
component with no reading yet (its figures are the prior's).
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import Asset, Component
from app.services import asset_figures

#: crack ÷ critical from which a component's health is ``critical`` and ``watch``
CRITICAL_FROM = 0.8
WATCH_FROM = 0.5
#: the health levels, best first
LEVELS = ("good", "uninspected", "watch", "critical")


@dataclass(frozen=True)
class BoundComponent:
    """One component bound to a unit of the system, with its health now."""

    asset_id: str
    asset_name: str
    component_id: str
    unit_id: str
    health: str
    crack_ratio: float | None
    rul_q05_cycles: float | None

    @property
    def severity(self) -> tuple[int, float]:
        """Worse is larger: the level, then the shorter RUL 5 % quantile."""
        return LEVELS.index(self.health), -(self.rul_q05_cycles if self.rul_q05_cycles is not None else 1e300)


def health_of(inspected: bool, crack_ratio: float | None) -> str:
    """A component's health level (module docstring)."""
    if not inspected:
        return "uninspected"
    if crack_ratio is not None and crack_ratio >= CRITICAL_FROM:
        return "critical"
    if crack_ratio is not None and crack_ratio >= WATCH_FROM:
        return "watch"
    return "good"


def bound_components(session: Session, tenant: str, system_id: str) -> list[BoundComponent]:
    """The components of the tenant's assets on ``system_id`` that are bound to a unit, worst first;
    another tenant's assets are never read."""
    if not isinstance(tenant, str) or not tenant:
        raise ValueError("tenant must be a non-empty string")
    rows = session.execute(
        select(Asset.id, Asset.name, Asset.version, Asset.seed, Component.id, Component.unit_id)
        .join(Component, Component.asset_id == Asset.id)
        .where(Asset.tenant == tenant, Asset.system_id == system_id, Component.unit_id.is_not(None))
        .order_by(Asset.name, Asset.id, Component.position)).all()
    figures: dict[str, asset_figures.AssetFigures | None] = {}
    out = []
    for aid, name, version, seed, cid, unit in rows:
        if aid not in figures:
            figures[aid] = asset_figures.asset_figures(session, tenant, aid, int(version), int(seed))
        f = figures[aid]
        c = next((c for c in f.components if c.id == cid), None) if f is not None else None
        if c is None:  # deleted meanwhile
            continue
        out.append(BoundComponent(asset_id=aid, asset_name=name, component_id=cid, unit_id=str(unit),
                                  health=health_of(c.inspected, c.crack_ratio), crack_ratio=c.crack_ratio,
                                  rul_q05_cycles=c.rul_q05))
    out.sort(key=lambda b: b.severity, reverse=True)
    return out
