"""``PUT /v1/systems/{id}`` and ``GET /v1/systems/{id}/revisions``: system revisions (SPEC §8.1).

A PUT takes the body of ``POST /v1/systems``, validated the same way (the same 422s), and stores it
as the system's next revision, answering what changed; nothing is stored when it fails. The
revisions are listed newest first.
"""

from __future__ import annotations

from fastapi import APIRouter
from sqlalchemy.orm import Session

from app.api.deps import SessionDep, TenantDep
from app.api.openapi_extras import operation_id
from app.api.problems import problem_responses
from app.fram.definition import SystemDefinition
from app.schemas.common import Limit, Offset
from app.schemas.system_revisions import (
    RevisionChanges,
    SystemRevised,
    SystemRevisionsPublic,
)
from app.schemas.systems import CouplingPublic, SystemCreate
from app.services import reconfiguration
from app.services import system_revisions as service
from app.services.system_revisions import Revised, validated_hook

router = APIRouter(prefix="/v1/systems", tags=["systems"], responses=problem_responses(401),
                   generate_unique_id_function=operation_id)


def revised_body(result: Revised) -> SystemRevised:
    """The answer to a revision: the system at its new revision, the changes and the components
    re-identified (the hook's return value, a list of ``ComponentReidentified`` objects; none without
    one). A hook given to the service through :func:`validated_hook` has had its value checked."""
    row = result.system
    return SystemRevised(id=row.id, name=row.name, revision=row.revision, units=row.n_units,
                         couplings=row.n_couplings, coupling=CouplingPublic.model_validate(row.coupling),
                         changes=RevisionChanges.model_validate(result.changes),
                         reidentified=service.REIDENTIFIED.validate_python(result.reidentified or []))


@router.put("/{system_id}", response_model=SystemRevised,
            summary="Store a new FRAM definition as the system's next revision and report what changed",
            responses=problem_responses(400, 404, 409, 413, 422))
def revise_system(system_id: str, definition: SystemCreate, session: SessionDep,
                  tenant: TenantDep) -> SystemRevised:
    """The body of ``POST /v1/systems``, validated the same way; 200 with revision r+1 (SPEC §8.1). Every
    component bound to the system is re-identified in the same transaction (app.services.reconfiguration)."""
    return revised_body(revise_and_reidentify(session, tenant, system_id, definition))


def revise_and_reidentify(session: Session, tenant: str, system_id: str, definition: SystemDefinition) -> Revised:
    """The revision stored, with its bound components' reconfiguration records, in one transaction."""
    return reconfiguration.revise(session, tenant, system_id, lambda hook: service.revise_system(
        session, tenant, system_id, definition, on_revision=validated_hook(hook)))


@router.get("/{system_id}/revisions", response_model=SystemRevisionsPublic,
            summary="List a system's revisions, newest first", responses=problem_responses(404, 422))
def list_system_revisions(system_id: str, session: SessionDep, tenant: TenantDep, limit: Limit = 50,
                          offset: Offset = 0) -> SystemRevisionsPublic:
    rows, total = service.list_revisions(session, tenant, system_id, limit, offset)
    return SystemRevisionsPublic(items=[service.revision_summary(r) for r in rows], total=total)
