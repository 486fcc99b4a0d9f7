"""System revisions: a new full definition as the next revision of a system (SPEC §8.1).

:func:`revise_system` validates a definition exactly as creation does, recomputes §2, works out
what changed (:func:`app.fram.revision_diff.revision_changes`), writes the revision row and the
system's row (which holds the current revision) and commits; nothing is stored when any step
fails. A caller can take part in the same transaction through ``on_revision`` (the components
bound to the system are re-identified that way). Earlier revisions stay readable
(:func:`get_revision`, :func:`list_revisions`).
"""

from __future__ import annotations

from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from typing import Any

from pydantic import TypeAdapter
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.db.models import System, SystemRevision, utcnow
from app.db.session import holds_write_turn, sqlite_write_turn
from app.fram.analysis import analyse
from app.fram.definition import SystemDefinition
from app.fram.graph_export import graph_json
from app.fram.revision_diff import RevisionState, revision_changes
from app.schemas.system_revisions import ComponentReidentified, RevisionChanges, SystemRevisionSummary
from app.services.errors import Conflict, NotFound
from app.services.systems import get_system, limited_network, revision_row, system_definition
from app.services.tenancy import owned

#: ``on_revision(session, row_after, before, after)``: called with the system's row as revised and
#: the coupling bodies (the stored ``coupling`` JSON) of the previous and the new revision, after the
#: rows are written (flushed) and before the commit, in the same transaction; its return value is
#: :attr:`Revised.reidentified`. Raising rolls everything back.
RevisionHook = Callable[[Session, System, dict[str, Any], dict[str, Any]], Any]
#: A system and what to read of it: its row (the current revision) or a revision's row (:func:`at_revision`).
SystemAt = tuple[System, System | SystemRevision]
#: The summary of the first revision, which records no changes.
FIRST_REVISION_SUMMARY = "initial revision"
#: What a revision hook returns: the components re-identified (``ComponentReidentified`` objects).
REIDENTIFIED = TypeAdapter(list[ComponentReidentified])


@dataclass(frozen=True)
class Revised:
    """The outcome of :func:`revise_system`: the system's row (now at the new revision), the new
    revision's row, its ``changes`` (also stored on that row) and what the hook returned (None
    without a hook)."""

    system: System
    revision: SystemRevision
    changes: dict[str, Any]
    reidentified: Any = None


def _write_turn(session: Session) -> AbstractContextManager[None]:
    """The SQLite write turn, unless this thread holds it already (a caller that needs other locks,
    an asset's say, takes them first and then the turn, and calls :func:`revise_system` inside)."""
    return nullcontext() if holds_write_turn() else sqlite_write_turn(session)


def _locked_system(session: Session, tenant: str, system_id: str) -> System:
    """The tenant's system, read afresh and locked for update (PostgreSQL; SQLite holds the write turn)."""
    row = session.scalars(select(System).where(System.id == system_id).with_for_update()
                          .execution_options(populate_existing=True)).first()
    row = owned(row, tenant)
    if row is None:
        raise NotFound(f"system {system_id!r} does not exist")
    return row


def _flush_revision(session: Session, system_id: str) -> None:
    """Write the revision's rows; a revision of that number stored meanwhile is a Conflict."""
    try:
        session.flush()
    except IntegrityError:
        raise Conflict(f"another revision of system {system_id!r} was stored at the same time; "
                       "read it and send yours again") from None


def revise_system(session: Session, tenant: str, system_id: str, definition: SystemDefinition,
                  on_revision: RevisionHook | None = None) -> Revised:
    """Store ``definition`` as the next revision of the tenant's system (SPEC §8.1) and commit.

    Validation is creation's (:func:`app.services.systems.limited_network`: DefinitionError, a 422
    at its field, for network-level errors and past the size limits); NotFound for an unknown
    system or another tenant's; Conflict when another revision of the system was stored at the
    same moment. ``on_revision`` (see :data:`RevisionHook`) is called once, after the revision row
    is added and the system's row updated and flushed, before the commit; if it raises, the
    transaction is rolled back and the error propagates. The write holds the SQLite write turn
    (taken here unless the calling thread holds it already).
    """
    if on_revision is not None and not callable(on_revision):
        raise TypeError(f"on_revision must be callable, got {type(on_revision).__name__}")
    graph = limited_network(definition)
    coupling = analyse(definition, graph)
    after_graph = graph_json(graph)
    with _write_turn(session):
        try:
            row = _locked_system(session, tenant, system_id)
            before_coupling = row.coupling
            changes = revision_changes(
                RevisionState(system_definition(row), before_coupling, row.graph),
                RevisionState(definition, coupling, after_graph))
            row.name = definition.name
            row.definition = definition.model_dump(mode="json", by_alias=True)
            row.coupling, row.graph = coupling, after_graph
            row.n_units, row.n_couplings = graph.number_of_nodes(), graph.number_of_edges()
            row.revision = row.revision + 1
            revision = revision_row(row, changes=changes, created_at=utcnow())
            session.add(revision)
            _flush_revision(session, system_id)
            reidentified = on_revision(session, row, before_coupling, coupling) if on_revision else None
            session.commit()
        except BaseException:
            session.rollback()
            raise
    return Revised(system=row, revision=revision, changes=changes, reidentified=reidentified)


def get_revision(session: Session, tenant: str, system_id: str, revision: int | None) -> SystemRevision:
    """Revision ``revision`` of the tenant's system (the current one when None); NotFound naming the
    revision (in its detail, and as an error at ``revision``) when the system has none of that
    number, or naming the system when it is unknown or another tenant's."""
    if revision is not None and (isinstance(revision, bool) or not isinstance(revision, int)):
        raise TypeError(f"revision must be an integer or None, got {type(revision).__name__}")
    row = get_system(session, tenant, system_id)
    number = row.revision if revision is None else revision
    found = session.get(SystemRevision, (row.id, number))
    if found is None:
        detail = f"system {system_id!r} has no revision {number} (its current revision is {row.revision})"
        raise NotFound(detail, errors=[{"loc": ["revision"], "msg": detail}])
    return found


def at_revision(session: Session, tenant: str, system_id: str,
                revision: int | None) -> SystemAt:
    """The tenant's system and what to read of it: the system's row itself (the current revision)
    when ``revision`` is None or the current one, else that revision's row (NotFound as
    :func:`get_revision`)."""
    row = get_system(session, tenant, system_id)
    if revision is None or revision == row.revision:
        return row, row
    return row, get_revision(session, tenant, system_id, revision)


def list_revisions(session: Session, tenant: str, system_id: str, limit: int,
                   offset: int) -> tuple[list[SystemRevision], int]:
    """A page of the system's revisions, newest first, and how many it has."""
    row = get_system(session, tenant, system_id)
    total = session.scalar(select(func.count()).select_from(SystemRevision)
                           .where(SystemRevision.system_id == row.id))
    rows = session.scalars(select(SystemRevision).where(SystemRevision.system_id == row.id)
                           .order_by(SystemRevision.revision.desc()).limit(limit).offset(offset)).all()
    return list(rows), int(total or 0)


def validated_hook(hook: RevisionHook) -> RevisionHook:
    """``hook`` with its return value validated as a list of ``ComponentReidentified`` objects inside
    the revision's transaction: a value of another shape fails the revision (rolled back) instead of
    its answer after the commit."""
    if not callable(hook):
        raise TypeError(f"hook must be callable, got {type(hook).__name__}")

    def checked(session: Session, row_after: System, before: dict[str, Any], after: dict[str, Any]) -> Any:
        return REIDENTIFIED.validate_python(hook(session, row_after, before, after) or [])
    return checked


def revision_summary(row: SystemRevision) -> SystemRevisionSummary:
    """One revision as the list of revisions answers it."""
    changes = None if row.changes is None else RevisionChanges.model_validate(row.changes)
    return SystemRevisionSummary(revision=row.revision, created_at=row.created_at, units=row.n_units,
                                 couplings=row.n_couplings,
                                 summary=FIRST_REVISION_SUMMARY if changes is None else changes.summary,
                                 changes=changes)
