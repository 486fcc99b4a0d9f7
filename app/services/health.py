"""What readiness reads of the database (SPEC §5, ``/readyz``)."""

from __future__ import annotations

from app.db.migrations import migration_status
from app.db.session import get_engine


def migration_state() -> tuple[str | None, str | None, bool]:
    """(current revision, head revision, reachable) of the service's database (:func:`migration_status`)."""
    return migration_status(get_engine())
