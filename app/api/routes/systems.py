"""``/v1/systems``: FRAM definitions and their coupling analysis (SPEC §2, §5).

The reads take ``?revision=n`` (SPEC §8.1): that revision instead of the current one, 404 when
the system has none of that number. Revising is :mod:`app.api.routes.system_revisions`.
"""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Response, status
from sqlalchemy.orm import Session

from app.api.deps import SessionDep, TenantDep
from app.api.openapi_extras import operation_id
from app.api.problems import located_in, problem_responses
from app.fram.graph_export import graph_dot, graph_graphml
from app.schemas.common import Limit, Offset, RevisionQuery
from app.schemas.systems import (
    AllocationPublic,
    CouplingPublic,
    GraphPublic,
    SystemCreate,
    SystemCreated,
    SystemPublic,
    SystemsPublic,
)
from app.services import system_revisions as revisions
from app.services import systems as service
from app.services.errors import Invalid

router = APIRouter(prefix="/v1/systems", tags=["systems"], responses=problem_responses(401),
                   generate_unique_id_function=operation_id)

GRAPH_MEDIA_TYPES = {"graphml": "application/graphml+xml", "dot": "text/vnd.graphviz"}


def at_revision(session: Session, tenant: str, system_id: str,
                revision: int | None) -> revisions.SystemAt:
    """The system and the revision to read (``?revision=``; an unknown one is a 404 at ``query.revision``)."""
    with located_in("query"):
        return revisions.at_revision(session, tenant, system_id, revision)


@router.post("", status_code=status.HTTP_201_CREATED, response_model=SystemCreated,
             summary="Store a FRAM system definition and compute its coupling indices",
             responses=problem_responses(400, 413, 422))
def create_system(definition: SystemCreate, session: SessionDep, tenant: TenantDep,
                  response: Response) -> SystemCreated:
    row = service.create_system(session, tenant, definition)
    response.headers["Location"] = f"/v1/systems/{row.id}"
    return service.system_created(row)


@router.get("", response_model=SystemsPublic, summary="List the tenant's systems",
            responses=problem_responses(422))
def list_systems(session: SessionDep, tenant: TenantDep, limit: Limit = 50,
                 offset: Offset = 0) -> SystemsPublic:
    rows, total = service.list_systems(session, tenant, limit, offset)
    return SystemsPublic(items=[service.system_summary(r) for r in rows], total=total)


@router.get("/{system_id}", response_model=SystemPublic, summary="Read a stored system",
            responses=problem_responses(404))
def read_system(system_id: str, session: SessionDep, tenant: TenantDep,
                revision: RevisionQuery = None) -> SystemPublic:
    row, stored = at_revision(session, tenant, system_id, revision)
    return SystemPublic(**service.system_summary(row, stored).model_dump(),
                        coupling=CouplingPublic.model_validate(stored.coupling), definition=stored.definition)


@router.delete("/{system_id}", status_code=status.HTTP_204_NO_CONTENT,
               summary="Delete a system that no asset uses", responses=problem_responses(404, 409))
def delete_system(system_id: str, session: SessionDep, tenant: TenantDep) -> Response:
    service.delete_system(session, tenant, system_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/{system_id}/coupling", response_model=CouplingPublic,
            summary="AHP weights, consistency ratios and per-unit coupling indices",
            responses=problem_responses(404))
def read_system_coupling(system_id: str, session: SessionDep, tenant: TenantDep,
                         revision: RevisionQuery = None) -> CouplingPublic:
    _, stored = at_revision(session, tenant, system_id, revision)
    return CouplingPublic.model_validate(stored.coupling)


@router.get(
    "/{system_id}/graph", response_model=GraphPublic,
    summary="The coupling network as node-link JSON, GraphML or DOT",
    responses={
        200: {"content": {media: {"schema": {"type": "string"}} for media in GRAPH_MEDIA_TYPES.values()}},
        **problem_responses(404, 422),
    },
)
def read_system_graph(system_id: str, session: SessionDep, tenant: TenantDep,
               format: Annotated[Literal["json", "graphml", "dot"], Query()] = "json",  # noqa: A002
               revision: RevisionQuery = None):
    _, stored = at_revision(session, tenant, system_id, revision)
    if format == "json":
        return GraphPublic.model_validate(stored.graph)
    graph = service.system_network(stored)
    text = graph_graphml(graph) if format == "graphml" else graph_dot(graph)
    return Response(content=text, media_type=GRAPH_MEDIA_TYPES[format])


@router.get("/{system_id}/allocation", response_model=AllocationPublic,
            summary="Split a particle budget across units by coupling loss (SPEC §2.4)",
            responses=problem_responses(404, 422))
def read_system_allocation(
    system_id: str, session: SessionDep, tenant: TenantDep,
    budget: Annotated[int, Query(ge=1, le=10_000_000, description="Total particles N.")],
    units: Annotated[str | None, Query(description="Comma-separated unit ids; all units when absent.")] = None,
) -> AllocationPublic:
    row = service.get_system(session, tenant, system_id)
    chosen = [u.strip() for u in units.split(",")] if units else None
    if chosen is not None and not all(chosen):
        raise Invalid.at(["query", "units"], "empty unit id in the list")
    with located_in("query"):
        allocation = service.allocation(row, budget, chosen)
    return AllocationPublic(budget=budget, allocation=allocation)
