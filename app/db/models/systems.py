"""Stored FRAM systems and their revisions (SPEC §3, §8.1)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    ForeignKey,
    Integer,
    String,
)
from sqlalchemy.orm import Mapped, mapped_column

from app.db.base import Base
from app.db.models.columns import utcnow
from app.db.types import UTCDateTime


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
