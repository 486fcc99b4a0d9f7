"""Fleet fits: a fleet's fitted prior and what it was fitted from (docs/fleets.md)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Index,
    Integer,
    String,
    Text,
)
from sqlalchemy.orm import Mapped, mapped_column

from app.db.base import Base
from app.db.models.columns import utcnow
from app.db.types import UTCDateTime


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
