"""Liveness, readiness and Prometheus metrics (SPEC §5)."""

from __future__ import annotations

from fastapi import APIRouter, Response
from fastapi.responses import JSONResponse
from prometheus_client import CONTENT_TYPE_LATEST
from pydantic import BaseModel

from app.api.openapi_extras import operation_id
from app.api.problems import problem_responses
from app.observability import metrics_text
from app.services.health import migration_state

router = APIRouter(tags=["operations"],
                   generate_unique_id_function=operation_id)


class Health(BaseModel):
    status: str


class Readiness(BaseModel):
    status: str
    database: bool
    migrations: str
    current_revision: str | None = None
    head_revision: str | None = None


@router.get("/healthz", response_model=Health, summary="Liveness: the process answers")
def healthz() -> Health:
    return Health(status="ok")


@router.get("/readyz", response_model=Readiness,
            summary="Readiness: the database is reachable and migrated to head",
            responses={503: {"model": Readiness, "description": "Not ready"}, **problem_responses(500)})
def readyz() -> Readiness | JSONResponse:
    current, head, reachable = migration_state()
    at_head = reachable and current == head
    body = Readiness(status="ready" if at_head else "not ready", database=reachable,
                     migrations="at head" if at_head else ("behind" if reachable else "unknown"),
                     current_revision=current, head_revision=head)
    if not at_head:
        return JSONResponse(body.model_dump(), status_code=503)
    return body


@router.get("/metrics", summary="Prometheus metrics",
            responses={200: {"content": {CONTENT_TYPE_LATEST: {"schema": {"type": "string"}}}}})
def metrics() -> Response:
    return Response(metrics_text(), media_type=CONTENT_TYPE_LATEST)
