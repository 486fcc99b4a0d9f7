"""ORM tables (SPEC §5 storage). The schema is owned by the Alembic migrations
in ``migrations/``; these classes must stay in step with them (a test compares
the migrated schema with this metadata)."""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Any, cast

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    Float,
    ForeignKey,
    ForeignKeyConstraint,
    Index,
    Integer,
    LargeBinary,
    String,
    Table,
    Text,
    false,
    text,
    true,
)
from sqlalchemy.orm import Mapped, mapped_column, relationship

from app.db.base import Base
from app.db.types import UTCDateTime


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


def table_of(model: type[Base]) -> Table:
    """The Core table of an ORM class (declared as a ``FromClause``; every class here maps one table)."""
    return cast(Table, model.__table__)


class System(Base):
    """A stored FRAM definition with its coupling indices, computed once per revision.

    The row holds the *current* revision (``revision``) so that reads stay one row; every
    revision, the current one too, is also a :class:`SystemRevision` (SPEC §8.1).
    """

    __tablename__ = "systems"

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    tenant: Mapped[str] = mapped_column(String(100), index=True)
    name: Mapped[str] = mapped_column(String(200))
    definition: Mapped[dict[str, Any]] = mapped_column(JSON)
    coupling: Mapped[dict[str, Any]] = mapped_column(JSON)
    graph: Mapped[dict[str, Any]] = mapped_column(JSON)
    n_units: Mapped[int] = mapped_column(Integer)
    n_couplings: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    #: the current revision's number (1 at creation; migration 0010 gave those stored before 1)
    revision: Mapped[int] = mapped_column(Integer, default=1, server_default="1")


class SystemRevision(Base):
    """One revision of a system: its definition and what §2 computed from it (SPEC §8.1).

    ``changes`` is what changed from the previous revision (app.fram.revision_diff), None for
    revision 1. Rows go with their system (ON DELETE CASCADE).
    """

    __tablename__ = "system_revisions"

    system_id: Mapped[str] = mapped_column(ForeignKey("systems.id", ondelete="CASCADE"), primary_key=True)
    revision: Mapped[int] = mapped_column(Integer, primary_key=True)
    definition: Mapped[dict[str, Any]] = mapped_column(JSON)
    coupling: Mapped[dict[str, Any]] = mapped_column(JSON)
    graph: Mapped[dict[str, Any]] = mapped_column(JSON)
    n_units: Mapped[int] = mapped_column(Integer)
    n_couplings: Mapped[int] = mapped_column(Integer)
    changes: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)

    @property
    def name(self) -> str:
        """The system's name in this revision (it is part of the definition)."""
        return str(self.definition["name"])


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
    ``snapshot_seq``; the tracker is that snapshot and the records after it replayed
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
    #: life record changed them (its tracker is replayed from these); None: never changed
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


class Measurement(Base):
    """A raw measurement as received and applied (the source of truth for replay).

    ``treatment`` is how it was applied (``normal``, ``robust`` or ``forced``; app.estimation.guard),
    which a replay repeats. A retracted measurement keeps its row, with ``retracted_at`` set, and
    no longer counts: replay skips it and another reading may take its cycles.
    """

    __tablename__ = "measurements"
    __table_args__ = (
        Index("uq_measurement_live_cycles", "asset_id", "component_id", "cycles", unique=True,
              sqlite_where=text("retracted_at IS NULL"), postgresql_where=text("retracted_at IS NULL")),
        # only readings sent with an id are looked up by it: the usual stream writes no page here
        Index("ix_measurement_client_id", "asset_id", "client_id",
              sqlite_where=text("client_id IS NOT NULL"), postgresql_where=text("client_id IS NOT NULL")),
        # also the index of the asset's foreign key (its rows are found by asset first)
        Index("ix_measurement_seq", "asset_id", "seq"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    asset_id: Mapped[str] = mapped_column(ForeignKey("assets.id", ondelete="CASCADE"))
    component_id: Mapped[str] = mapped_column(String(64))
    seq: Mapped[int] = mapped_column(Integer)
    client_id: Mapped[str | None] = mapped_column(String(200), nullable=True)
    cycles: Mapped[float] = mapped_column(Float)
    value: Mapped[float] = mapped_column(Float)
    sigma_m: Mapped[float | None] = mapped_column(Float, nullable=True)
    timestamp: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    received_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    treatment: Mapped[str] = mapped_column(String(16), default="normal", server_default="normal")
    retracted_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)


class LoadRecord(Base):
    """A declared load: from ``cycles`` on, the component runs at this load (SPEC §7).

    ``kind`` is ``delta_sigma_mpa`` or ``delta_p_n`` and ``value`` the range in that unit;
    ``stress_ratio`` is kept as given (None: the creation ratio). A component has at most one
    record per cycle count. Records are an input like the readings: the tracker integrates
    through them (app.services.loads), and one that lands before the component's last reading
    replays the component. ``client_id`` makes a retried batch idempotent.
    """

    __tablename__ = "load_records"
    __table_args__ = (
        Index("uq_load_record_cycles", "asset_id", "component_id", "cycles", unique=True),
        Index("ix_load_record_client_id", "asset_id", "client_id",
              sqlite_where=text("client_id IS NOT NULL"), postgresql_where=text("client_id IS NOT NULL")),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    asset_id: Mapped[str] = mapped_column(ForeignKey("assets.id", ondelete="CASCADE"))
    component_id: Mapped[str] = mapped_column(String(64))
    client_id: Mapped[str | None] = mapped_column(String(200), nullable=True)
    cycles: Mapped[float] = mapped_column(Float)
    kind: Mapped[str] = mapped_column(String(16))
    value: Mapped[float] = mapped_column(Float)
    stress_ratio: Mapped[float | None] = mapped_column(Float, nullable=True)
    received_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class LifeRecord(Base):
    """A life event of a component, applied between two of its readings like one (SPEC §8).

    ``kind`` is ``reconfiguration`` (a new particle count and disturbance scale, from a system
    revision or a rebinding) or ``renewal`` (a repair or replacement that starts life ``life``).
    ``cycles`` is where it acts (a reconfiguration's: the component's clock when it was made);
    ``after_cycles`` the component's last reading it follows (None: it precedes every reading).
    ``details`` holds the record's content (app.services.life_records).
    """

    __tablename__ = "life_records"
    __table_args__ = (Index("ix_life_records_component", "asset_id", "component_id", "id"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    asset_id: Mapped[str] = mapped_column(ForeignKey("assets.id", ondelete="CASCADE"))
    component_id: Mapped[str] = mapped_column(String(64))
    kind: Mapped[str] = mapped_column(String(16))
    cycles: Mapped[float] = mapped_column(Float)
    after_cycles: Mapped[float | None] = mapped_column(Float, nullable=True)
    life: Mapped[int] = mapped_column(Integer)
    details: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class MeasurementChange(Base):
    """The audit record of one retraction or correction of a stored measurement.

    ``before`` and ``after`` hold the measurement's value, sigma_m and treatment (``after`` is
    None for a retraction); ``key_name`` names the API key that asked (its fingerprint, never
    the key itself).
    """

    __tablename__ = "measurement_changes"
    __table_args__ = (Index("ix_measurement_changes_asset", "asset_id", "seq"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    asset_id: Mapped[str] = mapped_column(ForeignKey("assets.id", ondelete="CASCADE"))
    component_id: Mapped[str] = mapped_column(String(64))
    seq: Mapped[int] = mapped_column(Integer)
    action: Mapped[str] = mapped_column(String(16))
    before: Mapped[dict[str, Any]] = mapped_column(JSON)
    after: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    tenant: Mapped[str] = mapped_column(String(100))
    key_name: Mapped[str] = mapped_column(String(100))
    changed_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class HistoryEntry(Base):
    """The posterior summary after each applied measurement, for plots."""

    __tablename__ = "history"
    __table_args__ = (Index("ix_history_asset_component", "asset_id", "component_id", "seq"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    asset_id: Mapped[str] = mapped_column(ForeignKey("assets.id", ondelete="CASCADE"))
    component_id: Mapped[str] = mapped_column(String(64))
    seq: Mapped[int] = mapped_column(Integer)
    cycles: Mapped[float] = mapped_column(Float)
    summary: Mapped[dict[str, Any]] = mapped_column(JSON)


class FleetFitRecord(Base):
    """One fit of a fleet's population prior and noise levels, with its provenance (SPEC §6).

    ``status`` is ``running`` (a background fit not yet written), ``succeeded``
    (``result`` holds the fit) or ``failed`` (``error`` says why). ``members``
    lists the components whose stored measurements the fit was given.
    """

    __tablename__ = "fleet_fits"
    __table_args__ = (Index("ix_fleet_fits_tenant_fleet", "tenant", "fleet", "status"),)

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    tenant: Mapped[str] = mapped_column(String(100))
    fleet: Mapped[str] = mapped_column(String(64))
    status: Mapped[str] = mapped_column(String(16))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    settings: Mapped[dict[str, Any]] = mapped_column(JSON)
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    n_components: Mapped[int] = mapped_column(Integer)
    n_measurements: Mapped[int] = mapped_column(Integer)
    members: Mapped[list[dict[str, Any]]] = mapped_column(JSON)


class AlertConfig(Base):
    """A tenant's generation of alert rules and webhooks (docs/alerts.md).

    Bumped by every change to the tenant's rules or webhooks; a measurement's write checks
    it in its transaction, so a worker that evaluated with stale rules recomputes.
    """

    __tablename__ = "alert_configs"

    tenant: Mapped[str] = mapped_column(String(100), primary_key=True)
    generation: Mapped[int] = mapped_column(Integer, default=0)


class AlertRule(Base):
    """A tenant's alert rule: a scope (an asset, a component, a fleet or every asset) and a condition."""

    __tablename__ = "alert_rules"
    __table_args__ = (Index("ix_alert_rules_tenant", "tenant"),)

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    tenant: Mapped[str] = mapped_column(String(100))
    asset_id: Mapped[str | None] = mapped_column(ForeignKey("assets.id", ondelete="CASCADE"), nullable=True)
    component: Mapped[str | None] = mapped_column(String(64), nullable=True)
    fleet: Mapped[str | None] = mapped_column(String(64), nullable=True)
    #: ``failure_probability``, ``rul_quantile``, ``crack_mean_m`` or ``engine_event``
    kind: Mapped[str] = mapped_column(String(32))
    condition: Mapped[dict[str, Any]] = mapped_column(JSON)
    hysteresis: Mapped[float] = mapped_column(Float)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    #: a disabled rule is kept but decides nothing (its open alerts were cleared when it was disabled)
    enabled: Mapped[bool] = mapped_column(Boolean, default=True, server_default=true())


class AlertEvent(Base):
    """A rule raised or cleared on a component, by the measurement ``seq`` of the asset.

    ``position`` orders the feed (its cursor). An event that a replay, retraction or
    correction no longer derives keeps its row with ``superseded_at`` set.
    """

    __tablename__ = "alert_events"
    __table_args__ = (
        Index("ix_alert_events_tenant", "tenant", "position"),
        Index("ix_alert_events_asset", "asset_id", "component_id", "seq"),
        Index("uq_alert_events_id", "id", unique=True),
    )

    position: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    id: Mapped[str] = mapped_column(String(36))
    tenant: Mapped[str] = mapped_column(String(100))
    rule_id: Mapped[str] = mapped_column(String(36))
    asset_id: Mapped[str] = mapped_column(ForeignKey("assets.id", ondelete="CASCADE"))
    component_id: Mapped[str] = mapped_column(String(64))
    seq: Mapped[int] = mapped_column(Integer)
    type: Mapped[str] = mapped_column(String(16))
    cycles: Mapped[float] = mapped_column(Float)
    #: the values that decided it (the API's ``values``)
    evidence: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    superseded_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    #: a raised event an operator acknowledged: when, by which key (its fingerprint), and a note
    acknowledged_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    acknowledged_by: Mapped[str | None] = mapped_column(String(100), nullable=True)
    acknowledgement_note: Mapped[str | None] = mapped_column(String(500), nullable=True)


class Webhook(Base):
    """A tenant's webhook: where events are posted, signed with its secret."""

    __tablename__ = "webhooks"
    __table_args__ = (Index("ix_webhooks_tenant", "tenant"),)

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    tenant: Mapped[str] = mapped_column(String(100))
    url: Mapped[str] = mapped_column(String(2000))
    secret: Mapped[str] = mapped_column(String(200))
    events: Mapped[list[str]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class WebhookDelivery(Base):
    """The outbox: one row per webhook per event, written with the event, and its delivery log.

    ``status`` is ``pending`` (due at ``next_attempt_at``), ``delivered`` or ``failed`` (retries
    exhausted). A worker claims a row by setting ``claimed_until`` in one statement.
    """

    __tablename__ = "webhook_deliveries"
    __table_args__ = (
        Index("ix_webhook_deliveries_due", "status", "next_attempt_at"),
        Index("ix_webhook_deliveries_webhook", "webhook_id", "id"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    webhook_id: Mapped[str] = mapped_column(ForeignKey("webhooks.id", ondelete="CASCADE"))
    event_id: Mapped[str] = mapped_column(String(36))
    status: Mapped[str] = mapped_column(String(16))
    attempts: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime)
    next_attempt_at: Mapped[datetime] = mapped_column(UTCDateTime)
    claimed_until: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    claim: Mapped[str | None] = mapped_column(String(36), nullable=True)
    last_attempt_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
    last_status: Mapped[int | None] = mapped_column(Integer, nullable=True)
    last_error: Mapped[str | None] = mapped_column(Text, nullable=True)
    delivered_at: Mapped[datetime | None] = mapped_column(UTCDateTime, nullable=True)
