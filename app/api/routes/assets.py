"""``/v1/assets``: assets and the read side of their estimator sessions (SPEC §4.3, §5)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Response, status
from fastapi.concurrency import run_in_threadpool

from app.api.deps import SessionDep, TenantDep, database, session_factory
from app.api.openapi_extras import operation_id
from app.api.problems import located_in, problem_responses
from app.schemas.assets import AssetChange, AssetCreate, AssetPublic, AssetsPublic
from app.schemas.common import MAX_PAGE, Limit, Offset
from app.schemas.history import HistoryPublic
from app.schemas.measurements import MAX_SEQ
from app.schemas.rul import AssetRul
from app.schemas.state import AssetState
from app.services import assets as service
from app.services import readouts
from app.services.errors import Invalid
from app.services.replay import replay

router = APIRouter(prefix="/v1/assets", tags=["assets"], responses=problem_responses(401),
                   generate_unique_id_function=operation_id)


@router.post("", status_code=status.HTTP_201_CREATED, response_model=AssetPublic,
             summary="Create an asset whose components each get an estimator session",
             responses=problem_responses(400, 413, 422))
def create_asset(body: AssetCreate, session: SessionDep, tenant: TenantDep,
                 response: Response) -> AssetPublic:
    with located_in("body"):
        asset = service.create_asset(session, tenant, body)
    response.headers["Location"] = f"/v1/assets/{asset.id}"
    return service.asset_public(asset)


@router.get("", response_model=AssetsPublic, summary="List the tenant's assets",
            responses=problem_responses(422))
def list_assets(session: SessionDep, tenant: TenantDep, limit: Limit = 50, offset: Offset = 0) -> AssetsPublic:
    rows, total = service.list_assets(session, tenant, limit, offset)
    return AssetsPublic(items=[service.asset_public(a) for a in rows], total=total)


@router.get("/{asset_id}", response_model=AssetPublic, summary="Read an asset",
            responses=problem_responses(404))
def read_asset(asset_id: str, session: SessionDep, tenant: TenantDep) -> AssetPublic:
    return service.asset_public(service.get_asset(session, tenant, asset_id))


@router.patch("/{asset_id}", response_model=AssetPublic,
              summary="Set an asset's labels (e.g. mark a run-to-failure test record); nothing else changes",
              responses=problem_responses(400, 404, 413, 422))
def change_asset(asset_id: str, body: AssetChange, session: SessionDep, tenant: TenantDep) -> AssetPublic:
    with located_in("body"):
        return service.asset_public(service.change_asset(session, tenant, asset_id, body))


@router.delete("/{asset_id}", status_code=status.HTTP_204_NO_CONTENT,
               summary="Delete an asset with its measurements and sessions",
               responses=problem_responses(404))
def delete_asset(asset_id: str, session: SessionDep, tenant: TenantDep) -> Response:
    service.delete_asset(session, tenant, asset_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/{asset_id}/state", response_model=AssetState,
            summary="Posterior state of every component", responses=problem_responses(404))
def read_asset_state(asset_id: str, session: SessionDep, tenant: TenantDep) -> AssetState:
    asset = service.get_asset(session, tenant, asset_id)
    return AssetState.model_validate(readouts.asset_state(asset))


def parse_quantiles(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise Invalid.at(["query", "quantiles"], "quantiles must be comma-separated numbers") from None
    if not values or len(values) > 99 or not all(0.0 < q < 1.0 for q in values):
        raise Invalid.at(["query", "quantiles"], "between 1 and 99 quantiles, each strictly between 0 and 1")
    return values


@router.get("/{asset_id}/rul", response_model=AssetRul,
            summary="Remaining useful life per component and for the series system",
            responses=problem_responses(404, 422))
def read_asset_rul(
    asset_id: str, session: SessionDep, tenant: TenantDep,
    component: Annotated[str | None, Query(description="Only this component.")] = None,
    quantiles: Annotated[str, Query(description="Comma-separated quantiles in (0, 1).")] = "0.05,0.5,0.95",
    horizon_cycles: Annotated[float | None, Query(gt=0, le=1e12, description="Censoring horizon.")] = None,
    mode: Annotated[Literal["quadrature", "stochastic"], Query()] = "quadrature",
) -> AssetRul:
    asset = service.get_asset(session, tenant, asset_id)
    qs = parse_quantiles(quantiles)
    return AssetRul.model_validate(readouts.asset_rul(asset, component, qs, horizon_cycles, mode))


@router.get("/{asset_id}/history", response_model=HistoryPublic,
            summary="The posterior summary after each applied measurement",
            responses=problem_responses(404, 422))
def read_asset_history(asset_id: str, session: SessionDep, tenant: TenantDep,
                 component: Annotated[str | None, Query()] = None,
                 life: Annotated[int | None, Query(ge=1, le=MAX_SEQ, description="Only this life's rows "
                                                   "(SPEC §8.2).")] = None,
                 limit: Limit = MAX_PAGE, offset: Offset = 0) -> HistoryPublic:
    asset = service.get_asset(session, tenant, asset_id)
    items, total = readouts.asset_history(session, asset, component, limit, offset, life)
    return HistoryPublic.model_validate({"items": items, "total": total})


@router.post("/{asset_id}/replay", response_model=AssetState,
             summary="Rebuild every session from the stored raw measurements",
             responses=problem_responses(404))
async def replay_asset(asset_id: str, tenant: TenantDep) -> AssetState:
    def work() -> AssetState:
        replay(database(), tenant, asset_id)
        with session_factory()() as session:
            asset = service.get_asset(session, tenant, asset_id)
            return AssetState.model_validate(readouts.asset_state(asset))

    return await run_in_threadpool(work)
