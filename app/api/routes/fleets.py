"""``/v1/fleets``: population priors fitted from a fleet's stored measurements (SPEC §6)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, Path, Query, Response, status

from app.api.deps import SessionDep, TenantDep, session_factory
from app.api.openapi_extras import operation_id
from app.api.problems import problem_responses
from app.estimation.fleet.settings import FleetSettings
from app.schemas.common import Limit, Offset
from app.schemas.fleets import (
    FLEET_NAME_PATTERN,
    FleetFitPublic,
    FleetsPublic,
    FleetSummary,
    LatestFit,
)
from app.services import fleets as service

router = APIRouter(prefix="/v1/fleets", tags=["fleets"], responses=problem_responses(401),
                   generate_unique_id_function=operation_id)

NamePath = Annotated[str, Path(min_length=1, max_length=64, pattern=FLEET_NAME_PATTERN,
                               description="The fleet label, tenant-scoped.")]


@router.post("/{name}/prior", status_code=status.HTTP_201_CREATED, response_model=FleetFitPublic,
             summary="Fit the fleet's population prior and noise levels from its stored measurements",
             responses={202: {"model": FleetFitPublic,
                              "description": "The fit runs in the background; poll its Location."},
                        **problem_responses(400, 404, 413, 422)})
def fit_fleet_prior(
    name: NamePath, session: SessionDep, tenant: TenantDep, response: Response,
    settings: Annotated[FleetSettings | None, Body()] = None,
    wait: Annotated[bool, Query(description="false: always run in the background (202).")] = True,
) -> FleetFitPublic:
    row = service.start_fit(session, session_factory(), tenant, name, settings or FleetSettings(), wait=wait)
    response.headers["Location"] = service.fit_location(row)
    if row.status == "running":
        response.status_code = status.HTTP_202_ACCEPTED
    return service.fit_public(row)


@router.get("/{name}/prior", response_model=FleetFitPublic, summary="The fleet's latest succeeded fit",
            responses=problem_responses(404, 422))
def read_fleet_prior(name: NamePath, session: SessionDep, tenant: TenantDep) -> FleetFitPublic:
    return service.fit_public(service.latest_prior(session, tenant, name))


@router.get("/{name}/prior/fits/{fit_id}", response_model=FleetFitPublic,
            summary="One fit of the fleet: running, succeeded (with its result) or failed (with the error)",
            responses=problem_responses(404, 422))
def read_fleet_fit(name: NamePath, fit_id: Annotated[str, Path(max_length=36)], session: SessionDep,
             tenant: TenantDep) -> FleetFitPublic:
    return service.fit_public(service.get_fit(session, tenant, name, fit_id))


@router.get("", response_model=FleetsPublic, summary="List the tenant's fleets with member counts",
            responses=problem_responses(422))
def list_fleets(session: SessionDep, tenant: TenantDep, limit: Limit = 50, offset: Offset = 0) -> FleetsPublic:
    rows, total = service.list_fleets(session, tenant, limit, offset)
    items = [FleetSummary(name=r.name, n_assets=r.n_assets, n_components=r.n_components,
                          n_measurements=r.n_measurements,
                          latest_fit=LatestFit(id=r.latest_fit[0], finished_at=r.latest_fit[1])
                          if r.latest_fit else None)
             for r in rows]
    return FleetsPublic(items=items, total=total)
