"""What the table modules share: the default of a timestamp column and the Core table of a model."""

from __future__ import annotations

from datetime import datetime, timezone
from typing import cast

from sqlalchemy import (
    Table,
)

from app.db.base import Base


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


def table_of(model: type[Base]) -> Table:
    """The Core table of an ORM class (declared as a ``FromClause``; every class here maps one table)."""
    return cast(Table, model.__table__)
