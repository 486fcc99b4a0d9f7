"""The tenant-scoped lookup of a stored row (SPEC §5, "Tenancy"): one rule for every resource.

A row of another tenant is answered exactly as a row that does not exist, so an id reveals nothing
across tenants. Each resource's ``get_*`` (:func:`app.services.assets.get_asset`,
:func:`app.services.systems.get_system`, :func:`app.services.webhooks.get_webhook`,
:func:`app.services.alert_rules.get_rule`, :func:`app.services.fleets.get_fit`) goes through
:func:`tenant_row` and raises its own 404; the API routes and the dashboard call those. A row read
another way (locked for update, or a Core row of the write path) passes through :func:`owned`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

from sqlalchemy.orm import Session
from sqlalchemy.orm.interfaces import ORMOption

RowT = TypeVar("RowT")


def owned(row: RowT | None, tenant: str) -> RowT | None:
    """``row`` when it is the tenant's; None when it is missing or another tenant's."""
    return row if row is not None and getattr(row, "tenant") == tenant else None  # noqa: B009


def tenant_row(session: Session, model: type[RowT], tenant: str, row_id: Any,
               options: Sequence[ORMOption] = ()) -> RowT | None:
    """The ``model`` row of primary key ``row_id`` when it is the tenant's, None otherwise.

    ``options`` are the loader options of :meth:`Session.get` (eager or deferred columns).
    """
    return owned(session.get(model, row_id, options=options), tenant)
