"""``/v1/assets/{id}/forecasts``: the RUL under a planned future duty, a read (SPEC §7.4; docs/duty.md)."""

from __future__ import annotations

from fastapi import APIRouter

from app.api.deps import SessionDep, TenantDep
from app.api.openapi_extras import operation_id
from app.api.problems import problem_responses
from app.schemas.loads import ForecastIn
from app.schemas.rul import AssetRul
from app.services import assets as assets_service
from app.services import readouts

router = APIRouter(prefix="/v1/assets", tags=["forecasts"], responses=problem_responses(401),
                   generate_unique_id_function=operation_id)


@router.post("/{asset_id}/forecasts", response_model=AssetRul,
             summary="The RUL of GET /rul under a planned future duty, from each component's clock; stores nothing",
             responses=problem_responses(404, 413, 415, 422))
def post_forecast(asset_id: str, body: ForecastIn, session: SessionDep, tenant: TenantDep) -> AssetRul:
    asset = assets_service.get_asset(session, tenant, asset_id)
    duty = [block.model_dump(exclude_none=True) for block in body.future_duty]
    answer = readouts.asset_rul(asset, body.component, tuple(body.quantiles), body.horizon_cycles, body.mode,
                                future_duty=duty)
    return AssetRul.model_validate(answer)
