"""Per-tenant quotas: how many assets, and how many particles in all, a tenant may hold.

An operator who shares one service between teams sets ``TENANT_QUOTAS`` (JSON,
``"*"`` for every tenant not named). The check runs where an asset is created,
inside its transaction and under a per-tenant lock (the SQLite write turn, or
a transaction-scoped PostgreSQL advisory lock), so two creations racing for
the last slot cannot both get it. Without quotas nothing is counted.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager

from sqlalchemy import func, select, text
from sqlalchemy.orm import Session

from app.config import TenantQuota, get_settings
from app.db.models import Asset, Component
from app.db.session import sqlite_write_turn
from app.services.errors import Invalid


class QuotaExceeded(Invalid):
    """A creation that would take a tenant past its quota (422, naming the quota and its value)."""

    type = "urn:resonance:problem:quota-exceeded"


def tenant_usage(session: Session, tenant: str) -> tuple[int, int]:
    """(assets, particles over all components) the tenant holds now."""
    assets = session.scalar(select(func.count()).select_from(Asset).where(Asset.tenant == tenant))
    particles = session.scalar(
        select(func.coalesce(func.sum(Component.n_particles), 0))
        .join(Asset, Component.asset_id == Asset.id).where(Asset.tenant == tenant))
    return int(assets or 0), int(particles or 0)


@contextmanager
def quota_guard(session: Session, tenant: str, particle_counts: Sequence[int]) -> Iterator[None]:
    """Check the new asset against the tenant's quota and hold the tenant's lock until it is stored.

    Wrap the creation and its commit; without a quota for ``tenant`` this does nothing.
    """
    quota = get_settings().quota_for(tenant)
    if quota is None or (quota.assets is None and quota.particles is None):
        yield
        return
    with sqlite_write_turn(session):
        if session.get_bind().dialect.name == "postgresql":
            session.execute(text("SELECT pg_advisory_xact_lock(hashtextextended(:key, 0))"),
                            {"key": f"resonance-quota:{tenant}"})
        _check(quota, tenant, *tenant_usage(session, tenant), sum(particle_counts))
        yield


def _check(quota: TenantQuota, tenant: str, assets: int, particles: int, adding: int) -> None:
    if quota.assets is not None and assets + 1 > quota.assets:
        raise QuotaExceeded.at([], f"tenant {tenant!r} has {assets:,} assets; its quota "
                                         f"(TENANT_QUOTAS assets) is {quota.assets:,}")
    if quota.particles is not None and particles + adding > quota.particles:
        raise QuotaExceeded.at(["components"],
                               f"this asset's {adding:,} particles would bring tenant {tenant!r} to "
                               f"{particles + adding:,}, over its quota (TENANT_QUOTAS particles) of "
                               f"{quota.particles:,}")
