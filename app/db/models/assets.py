"""Assets, their components, a component's stored parameters and the stored ranking figures
(SPEC §5 storage)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    Float,
    ForeignKey,
    ForeignKeyConstraint,
    Integer,
    LargeBinary,
    String,
    false,
)
from sqlalchemy.orm import Mapped, mapped_column, relationship

from app.db.base import Base
from app.db.models.columns import utcnow
from app.db.types import UTCDateTime


class Asset(Base):
    """A physical asset whose components each carry an estimator session."""

    __tablename__ = "assets"

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    tenant: Mapped[str] = mapped_column(String(100), index=True)
    name: Mapped[str] = mapped_column(String(200))
    system_id: Mapped[str | None] = mapped_column(
        ForeignKey("systems.id", ondelete="RESTRICT"), nullable=True, index=True
    )
    particle_budget: Mapped[int | None] = mapped_column(Integer, nullable=True)
    #: the fleet label its components inherit (SPEC §6); None for none
    fleet: Mapped[str | None] = mapped_column(String(64), nullable=True)
    #: the asset's labels, sorted, no duplicates (``test-record`` marks a run-to-failure test record)
    labels: Mapped[list[str]] = mapped_column(JSON, default=list, server_default="[]")
    seed: Mapped[int] = mapped_column(BigInteger)
    version: Mapped[int] = mapped_column(Integer, default=0)
    #: measurements retracted so far: a new measurement's ``seq`` counts them too
    retracted_measurements: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)

    components: Mapped[list["Component"]] = relationship(
        back_populates="asset",
        cascade="all, delete-orphan",
        order_by="Component.position",
        passive_deletes=True,
    )


class Component(Base):
    """One monitored component of an asset and the latest snapshot of its estimator.

    ``state`` is the estimator snapshot without its static parameters (format 4),
    which live in :class:`ComponentParameters` and are rewritten only when they
    change; a snapshot stored before that split holds them itself (format 3).
    The snapshot holds every live record of the component up to the asset's record
    ``snapshot_seq``; the session is that snapshot and the records after it replayed
    (docs/sessions.md, "Persistence"). ``last_cycles`` and ``n_measurements`` describe the
    snapshot, ``snapshot_platform`` the platform it was made on
    (:mod:`app.estimation.platform`; None: stored before platforms were recorded).
    """

    __tablename__ = "components"

    asset_id: Mapped[str] = mapped_column(
        ForeignKey("assets.id", ondelete="CASCADE"), primary_key=True
    )
    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    position: Mapped[int] = mapped_column(Integer)
    unit_id: Mapped[str | None] = mapped_column(String(64), nullable=True)
    model: Mapped[dict[str, Any]] = mapped_column(JSON)
    estimator: Mapped[dict[str, Any]] = mapped_column(JSON)
    method: Mapped[str] = mapped_column(String(32))
    n_particles: Mapped[int] = mapped_column(Integer)
    disturbance_scale: Mapped[float] = mapped_column(Float)
    seed: Mapped[int] = mapped_column(BigInteger)
    state: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)  # loaded on a cache miss only
    last_cycles: Mapped[float | None] = mapped_column(Float, nullable=True)
    n_measurements: Mapped[int] = mapped_column(Integer, default=0)
    #: the asset's last record (``Measurement.seq``) the snapshot holds
    snapshot_seq: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    snapshot_platform: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    #: the session was rebuilt from its records because its snapshot came from another platform
    rebuilt_on_other_platform: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    #: the version of the creation defaults its model and estimator were resolved with
    #: (app.estimation.defaults.DEFAULTS_VERSION; migration 0009 resolved those stored before at 1)
    defaults_version: Mapped[int] = mapped_column(Integer, default=1, server_default="1")
    #: the effective fleet label (the component's own, else the asset's, else its ``from_fleet``)
    fleet: Mapped[str | None] = mapped_column(String(64), nullable=True, index=True)
    #: where a ``from_fleet`` prior came from: ``{"fleet", "fit_id", "fitted_at"}`` (SPEC §6)
    prior_source: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    #: ``{"n_particles", "disturbance_scale", "unit_id"}`` the component was created with, once a
    #: life record changed them (its session is replayed from these); None: never changed
    initial: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    #: a revision of the system removed the unit the component is bound to (SPEC §8.1)
    unit_removed: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())

    asset: Mapped[Asset] = relationship(back_populates="components")
    parameters: Mapped["ComponentParameters"] = relationship(
        cascade="all, delete-orphan", passive_deletes=True, uselist=False,
    )


class StoredFigures(Base):
    """An asset's overview figures at one version (app.services.asset_summary), kept across restarts.

    A row is used only while ``version`` is the asset's and ``engine`` the running code's (its figures
    format, the package version and the platform): the figures depend on those alone. Deleted with the
    asset.
    """

    __tablename__ = "asset_figures"

    asset_id: Mapped[str] = mapped_column(ForeignKey("assets.id", ondelete="CASCADE"), primary_key=True)
    version: Mapped[int] = mapped_column(Integer)
    engine: Mapped[str] = mapped_column(String(200))
    payload: Mapped[bytes] = mapped_column(LargeBinary)


class ComponentParameters(Base):
    """The parameter snapshot of a component's estimator (log10 C and m; SPEC §5 sessions).

    ``digest`` is the snapshot's SHA-256 (hex), the name its state snapshot
    refers to it by; the write is skipped when it has not changed. Empty for a
    component whose state still holds its parameters.
    """

    __tablename__ = "component_parameters"
    __table_args__ = (
        ForeignKeyConstraint(["asset_id", "component_id"], ["components.asset_id", "components.id"],
                             ondelete="CASCADE"),
    )

    asset_id: Mapped[str] = mapped_column(String(36), primary_key=True)
    component_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    digest: Mapped[str] = mapped_column(String(64))
    snapshot: Mapped[bytes] = mapped_column(LargeBinary)
