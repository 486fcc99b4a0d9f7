"""``/v1/assets/{id}/components/{component}/renewals`` and ``/life-records``: a component's lives (SPEC §8;
docs/reconfiguration.md)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Response, status
from fastapi.concurrency import run_in_threadpool

from app.api.deps import SessionDep, TenantDep, database
from app.api.openapi_extras import operation_id
from app.api.problems import problem_responses
from app.schemas.life_records import LifeRecordPublic, LifeRecordsPublic, RenewalCreate, RenewalStored
from app.schemas.measurements import MAX_SEQ
from app.services import life_records as service
from app.services.assets import get_asset
from app.services.errors import NotFound, ServiceError

router = APIRouter(prefix="/v1/assets", tags=["renewals"], responses=problem_responses(401),
                   generate_unique_id_function=operation_id)

RecordId = Annotated[int, Path(ge=1, le=MAX_SEQ, description="The stored record's ``record_id``.")]
ComponentPath = Annotated[str, Path(min_length=1, max_length=64)]


def _component(session: SessionDep, tenant: str, asset_id: str, component: str) -> None:
    asset = get_asset(session, tenant, asset_id)
    if component not in {c.id for c in asset.components}:
        raise NotFound(f"asset {asset_id!r} has no component {component!r}")


@router.post("/{asset_id}/components/{component}/renewals", response_model=RenewalStored,
             status_code=status.HTTP_201_CREATED,
             summary="Renew a component after a repair or a replacement: its next life starts (SPEC §8.2)",
             responses={200: {"description": "The same renewal was stored already (a duplicate).",
                              "model": RenewalStored},
                        **problem_responses(404, 409, 413, 415, 422)})
async def post_renewal(asset_id: str, component: ComponentPath, body: RenewalCreate, tenant: TenantDep,
                       session: SessionDep, response: Response) -> RenewalStored:
    try:
        result = await run_in_threadpool(service.renew, database(), tenant, asset_id, component, body)
    except ServiceError as exc:
        raise exc.located(["body"]) from None
    if result.duplicate:
        response.status_code = status.HTTP_200_OK
    else:
        stored = service.list_life_records(session, asset_id, component, "renewal")[-1]
        result.record = service.public(stored)
        response.headers["Location"] = f"/v1/assets/{asset_id}/components/{component}/renewals/{stored.id}"
    return RenewalStored.model_validate({"record": result.record, "duplicate": result.duplicate,
                                         "state": {"id": component, **result.state}})


@router.get("/{asset_id}/components/{component}/renewals", response_model=LifeRecordsPublic,
            summary="The component's renewals, oldest first", responses=problem_responses(404, 422))
def list_renewals(asset_id: str, component: ComponentPath, session: SessionDep, tenant: TenantDep) -> LifeRecordsPublic:
    _component(session, tenant, asset_id, component)
    rows = service.list_life_records(session, asset_id, component, "renewal")
    return LifeRecordsPublic(items=[LifeRecordPublic.model_validate(service.public(r)) for r in rows], total=len(rows))


@router.delete("/{asset_id}/components/{component}/renewals/{record_id}", response_model=RenewalStored,
               summary="Delete the component's last renewal, whose life has no reading; the component is "
                       "replayed without it", responses=problem_responses(404, 409, 422))
async def delete_renewal(asset_id: str, component: ComponentPath, record_id: RecordId,
                         tenant: TenantDep) -> RenewalStored:
    result = await run_in_threadpool(service.delete_renewal, database(), tenant, asset_id, component, record_id)
    return RenewalStored.model_validate({"record": result.record, "duplicate": False,
                                         "state": {"id": component, **result.state}})


@router.get("/{asset_id}/components/{component}/life-records", response_model=LifeRecordsPublic,
            summary="The component's life records (renewals and reconfigurations), oldest first",
            responses=problem_responses(404, 422))
def list_life_records(asset_id: str, component: ComponentPath, session: SessionDep,
                      tenant: TenantDep) -> LifeRecordsPublic:
    _component(session, tenant, asset_id, component)
    rows = service.list_life_records(session, asset_id, component)
    return LifeRecordsPublic(items=[LifeRecordPublic.model_validate(service.public(r)) for r in rows], total=len(rows))
