"""Systems: store FRAM definitions with their coupling indices (SPEC §2, §5).

Indices are computed once, when a system (or a revision of it, SPEC §8.1 and
:mod:`app.services.system_revisions`) is stored, and kept with it; reads return
the stored numbers. Creation writes revision 1.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from datetime import datetime
from typing import Any

import networkx as nx
from sqlalchemy import func, select
from sqlalchemy.orm import Session
from sqlalchemy.orm.interfaces import ORMOption

from app.config import get_settings
from app.db.models import Asset, System, SystemRevision, utcnow
from app.fram.allocation import allocate_particles
from app.fram.analysis import analyse
from app.fram.definition import SystemDefinition
from app.fram.errors import DefinitionError, NetworkTooLarge
from app.fram.graph_export import graph_json
from app.fram.network import build_network
from app.fram.xfmv import load_xfmv
from app.schemas.systems import CouplingPublic, SystemCreated, SystemSummary
from app.services.errors import Conflict, Invalid, NotFound
from app.services.tenancy import tenant_row

#: The setting behind each size limit of a stored system (docs/security.md, "Systems").
LIMIT_SETTINGS = {"units": "MAX_SYSTEM_UNITS", "couplings": "MAX_SYSTEM_COUPLINGS",
                  "shared_labels": "MAX_SYSTEM_SHARED_LABELS"}


@contextmanager
def naming_limits() -> Iterator[None]:
    """A size limit passed inside is a DefinitionError (a 422 at its field) that names its setting."""
    try:
        yield
    except NetworkTooLarge as exc:
        setting = LIMIT_SETTINGS[exc.limit]
        raise DefinitionError([{"loc": e["loc"], "msg": f"{e['msg']} ({setting})"} for e in exc.errors]) from None


def limited_network(definition: SystemDefinition) -> nx.DiGraph:
    """The definition's network, refused (DefinitionError naming the setting) past the size limits
    before the work grows with it: units are counted first, couplings while the labels are matched."""
    settings = get_settings()
    with naming_limits():
        return build_network(definition, max_units=settings.max_system_units,
                             max_couplings=settings.max_system_couplings,
                             max_shared_labels=settings.max_system_shared_labels)


def read_xfmv(data: bytes, options: dict | None) -> tuple[SystemDefinition, list[str]]:
    """An ``.xfmv`` upload as a definition and its notes; its functions are counted against
    ``MAX_SYSTEM_UNITS`` before any is read, its name-matched couplings against ``MAX_SYSTEM_COUPLINGS``."""
    settings = get_settings()
    with naming_limits():
        return load_xfmv(data, options=options, max_functions=settings.max_system_units,
                         max_couplings=settings.max_system_couplings)


def create_system(session: Session, tenant: str, definition: SystemDefinition) -> System:
    """Validate, analyse and store a definition; raises DefinitionError on network-level errors
    and past the size limits (:func:`limited_network`).

    The network is built once (which runs the network-level checks) and handed to the analysis.
    """
    graph = limited_network(definition)
    row = System(
        id=str(uuid.uuid4()),
        tenant=tenant,
        name=definition.name,
        definition=definition.model_dump(mode="json", by_alias=True),
        coupling=analyse(definition, graph),
        graph=graph_json(graph),
        n_units=graph.number_of_nodes(),
        n_couplings=graph.number_of_edges(),
        revision=1,
        created_at=utcnow(),
    )
    session.add(row)
    session.flush()  # the system's row first: the revision refers to it
    session.add(revision_row(row, changes=None, created_at=row.created_at))
    session.commit()
    return row


def revision_row(row: System, changes: dict[str, Any] | None, created_at: datetime) -> SystemRevision:
    """The revision record of the system's current revision (``row.revision``), SPEC §8.1."""
    return SystemRevision(system_id=row.id, revision=row.revision, definition=row.definition,
                          coupling=row.coupling, graph=row.graph, n_units=row.n_units,
                          n_couplings=row.n_couplings, changes=changes, created_at=created_at)


def get_system(session: Session, tenant: str, system_id: str, options: Sequence[ORMOption] = ()) -> System:
    """The tenant's system, or NotFound (another tenant's id is not found either; :mod:`app.services.tenancy`).

    ``options``: loader options, e.g. the dashboard's deferred definition and network."""
    row = tenant_row(session, System, tenant, system_id, options)
    if row is None:
        raise NotFound(f"system {system_id!r} does not exist")
    return row


def find_system_by_name(session: Session, tenant: str, name: str) -> System | None:
    return session.scalars(
        select(System).where(System.tenant == tenant, System.name == name).limit(1)
    ).first()


def list_systems(session: Session, tenant: str, limit: int, offset: int) -> tuple[list[System], int]:
    total = session.scalar(select(func.count()).select_from(System).where(System.tenant == tenant))
    rows = session.scalars(
        select(System).where(System.tenant == tenant)
        .order_by(System.created_at, System.id).limit(limit).offset(offset)
    ).all()
    return list(rows), int(total or 0)


def delete_system(session: Session, tenant: str, system_id: str) -> None:
    """Delete a system; Conflict while assets still use it."""
    row = get_system(session, tenant, system_id)
    users = session.scalar(select(func.count()).select_from(Asset).where(Asset.system_id == row.id))
    if users:
        raise Conflict(f"system {system_id!r} is used by {users} asset(s); delete them first")
    session.delete(row)
    session.commit()


def system_definition(row: System | SystemRevision) -> SystemDefinition:
    return SystemDefinition.model_validate(row.definition)


def system_network(row: System | SystemRevision) -> nx.DiGraph:
    """Rebuild the stored system's network from its definition."""
    return build_network(system_definition(row))


def coupling_losses(row: System) -> dict[str, float]:
    return {u["id"]: float(u["coupling_loss"]) for u in row.coupling["units"]}


def allocation(row: System, budget: int, units: Sequence[str] | None) -> dict[str, int]:
    """Particle allocation of ``budget`` over ``units`` (all units when None), SPEC §2.4; errors at
    ``units`` or ``budget``."""
    losses = coupling_losses(row)
    chosen = list(units) if units else list(losses)
    unknown = [u for u in chosen if u not in losses]
    if unknown:
        raise Invalid.at(["units"], f"unknown unit(s) {', '.join(unknown)} in system {row.id}")
    if len(set(chosen)) != len(chosen):
        raise Invalid.at(["units"], "a unit is listed more than once")
    try:
        return allocate_particles(budget, chosen, losses)
    except ValueError as exc:
        raise Invalid.at(["budget"], str(exc)) from exc


def system_created(row: System) -> SystemCreated:
    """The answer to a stored system: its id, size and coupling indices."""
    return SystemCreated(id=row.id, name=row.name, units=row.n_units, couplings=row.n_couplings,
                         coupling=CouplingPublic.model_validate(row.coupling))


def system_summary(row: System, stored: System | SystemRevision | None = None) -> SystemSummary:
    """The system ``row`` as ``stored`` describes it (its current revision when None)."""
    at = row if stored is None else stored
    return SystemSummary(id=row.id, name=at.name, description=at.definition.get("description"),
                         units=at.n_units, couplings=at.n_couplings, created_at=row.created_at,
                         revision=at.revision)
