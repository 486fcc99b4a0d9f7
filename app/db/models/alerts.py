"""Alert configuration, rules and events, webhooks and their deliveries (docs/alerts.md)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    true,
)
from sqlalchemy.orm import Mapped, mapped_column

from app.db.base import Base
from app.db.models.columns import utcnow
from app.db.types import UTCDateTime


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
