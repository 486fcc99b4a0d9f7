"""``/v1/assets/summary``: every asset of the tenant with its ranking figures, riskiest first (docs/ui.md)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from app.api.deps import SessionDep, TenantDep
from app.api.openapi_extras import operation_id
from app.api.problems import problem_responses
from app.schemas.asset_summary import AssetSummaries
from app.schemas.assets import MAX_LABELS, AssetLabel
from app.schemas.common import Limit, Offset
from app.services import asset_summary as service

router = APIRouter(prefix="/v1/assets", tags=["assets"], responses=problem_responses(401),
                   generate_unique_id_function=operation_id)


@router.get("/summary", response_model=AssetSummaries,
            summary="Every asset's RUL 5 % quantile, median, failure probability and driving component, "
                    "by RUL 5 % quantile",
            responses=problem_responses(422))
def read_assets_summary(
    session: SessionDep, tenant: TenantDep,
    horizon_cycles: Annotated[float | None, Query(gt=0, le=1e12, description=(
        "The horizon of failure_probability (cycles from each asset's clock); by default the median over "
        "the inspected assets of their RUL median."))] = None,
    label: Annotated[list[AssetLabel], Query(max_length=MAX_LABELS, description=(
        "Only the assets carrying every one of these labels (repeat the parameter for several)."))] = [],  # noqa: B006
    exclude_label: Annotated[list[AssetLabel], Query(max_length=MAX_LABELS, description=(
        "Leave out the assets carrying any of these labels: ``exclude_label=test-record`` ranks the assets in "
        "service without the run-to-failure test records."))] = [],  # noqa: B006
    limit: Limit = 50, offset: Offset = 0,
) -> AssetSummaries:
    """The tenant's assets sorted by the system RUL's 5 % quantile, ascending (never-inspected assets and
    those whose 5 % quantile never fails last), paged. Each asset's figures are those of ``GET …/rul``
    at its current version, computed once per version. The label filters narrow the rows before the
    ranking: the default horizon and the saturated share are of the assets kept."""
    return AssetSummaries.model_validate(service.summary(session, tenant, horizon_cycles, limit, offset,
                                                         label, exclude_label))
