"""``/v1/assets/{id}/loads``: a component's declared load history (SPEC §7; docs/duty.md)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query
from fastapi.concurrency import run_in_threadpool

from app.api.deps import SessionDep, TenantDep, database
from app.api.openapi_extras import operation_id
from app.api.problems import problem_responses
from app.schemas.common import Limit, Offset
from app.schemas.loads import LoadRecordPatch, LoadRecordsIn, LoadRecordsPublic, LoadsApplied
from app.schemas.measurements import MAX_SEQ
from app.services import loads as service
from app.services.errors import ServiceError

router = APIRouter(prefix="/v1/assets", tags=["loads"], responses=problem_responses(401),
                   generate_unique_id_function=operation_id)

RecordId = Annotated[int, Path(ge=1, le=MAX_SEQ, description="The stored record's ``record_id``.")]


def _answer(asset_id: str, result: service.LoadsResult) -> LoadsApplied:
    state = {"asset_id": asset_id, "components": [{"id": cid, **block} for cid, block in result.states.items()]}
    return LoadsApplied.model_validate({"applied": result.applied, "duplicates": result.duplicates,
                                        "replayed": result.replayed, "state": state})


@router.post("/{asset_id}/loads", response_model=LoadsApplied,
             summary="Declare load records: from its cycles on, a component runs at the load",
             responses=problem_responses(404, 409, 413, 415, 422))
async def post_loads(asset_id: str, body: LoadRecordsIn, tenant: TenantDep) -> LoadsApplied:
    try:
        result = await run_in_threadpool(service.apply_loads, database(), tenant, asset_id, body.loads)
    except ServiceError as exc:
        raise exc.located(["body", "loads"]) from None
    return _answer(asset_id, result)


@router.get("/{asset_id}/loads", response_model=LoadRecordsPublic,
            summary="The stored load records, by component and cycles",
            responses=problem_responses(404, 422))
def list_loads(asset_id: str, session: SessionDep, tenant: TenantDep,
               component: Annotated[str | None, Query()] = None,
               limit: Limit = 100, offset: Offset = 0) -> LoadRecordsPublic:
    rows, total = service.list_loads(session, tenant, asset_id, component, limit, offset)
    return LoadRecordsPublic.model_validate({"items": [service.public(r) for r in rows], "total": total})


@router.patch("/{asset_id}/loads/{record_id}", response_model=LoadsApplied,
              summary="Change a stored load record; its component replays if the change reaches before its "
                      "last reading",
              responses=problem_responses(400, 404, 409, 413, 422))
async def patch_load(asset_id: str, record_id: RecordId, body: LoadRecordPatch, tenant: TenantDep) -> LoadsApplied:
    result = await run_in_threadpool(service.patch_load, database(), tenant, asset_id, record_id, body)
    return _answer(asset_id, result)


@router.delete("/{asset_id}/loads/{record_id}", response_model=LoadsApplied,
               summary="Remove a stored load record; its component replays if it lay before its last reading",
               responses=problem_responses(404, 422))
async def delete_load(asset_id: str, record_id: RecordId, tenant: TenantDep) -> LoadsApplied:
    result = await run_in_threadpool(service.delete_load, database(), tenant, asset_id, record_id)
    return _answer(asset_id, result)
