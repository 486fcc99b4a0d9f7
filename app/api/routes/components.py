"""``PATCH /v1/assets/{id}/components/{component}``: rebind a component to another unit (SPEC §8.1;
docs/reconfiguration.md)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path
from fastapi.concurrency import run_in_threadpool

from app.api.deps import TenantDep, database
from app.api.openapi_extras import operation_id
from app.api.problems import problem_responses
from app.schemas.life_records import ComponentPatch, ComponentRebound
from app.services import reconfiguration

router = APIRouter(prefix="/v1/assets", tags=["assets"], responses=problem_responses(401),
                   generate_unique_id_function=operation_id)

ComponentPath = Annotated[str, Path(min_length=1, max_length=64)]


@router.patch("/{asset_id}/components/{component}", response_model=ComponentRebound,
              summary="Rebind a component to another unit (or its asset to another system); the asset's "
                      "coupled components take the new allocation from their clock on",
              responses=problem_responses(400, 404, 409, 413, 415, 422))
async def patch_component(asset_id: str, component: ComponentPath, body: ComponentPatch,
                          tenant: TenantDep) -> ComponentRebound:
    result = await run_in_threadpool(reconfiguration.rebind, database(), tenant, asset_id, component,
                                     body.unit_id, body.system_id)
    return ComponentRebound.model_validate(result)
