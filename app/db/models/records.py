"""An asset's records, its truth: measurements, load and life records, measurement changes and
the history of estimates (SPEC §5, §7, §8)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    text,
)
from sqlalchemy.orm import Mapped, mapped_column

from app.db.base import Base
from app.db.models.columns import utcnow
from app.db.types import UTCDateTime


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
    record per cycle count. Records are an input like the readings: the session integrates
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
