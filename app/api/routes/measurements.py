"""``/v1/assets/{id}/measurements`` and ``/stream``: measurements in, estimates out (SPEC §5).

* ``application/json`` — a batch, applied all-or-nothing; one answer.
* ``application/x-ndjson`` — one measurement per line, applied as each line
  arrives; one estimate (or problem) per line streams back. Each line is its
  own transaction, so what was acknowledged stays applied if the stream breaks.
* WebSocket ``/stream`` — one measurement per message, one estimate or
  problem per message; errors do not close the socket.
"""

from __future__ import annotations

import json
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request, WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse
from pydantic import ValidationError

from app.api.deps import SessionDep, TenantDep, resolve_tenant
from app.api.problems import problem_responses, pydantic_errors
from app.db.session import get_sessionmaker
from app.schemas.assets import (
    Estimate,
    MeasurementBatch,
    MeasurementIn,
    MeasurementPublic,
    MeasurementsApplied,
    MeasurementsPublic,
)
from app.schemas.common import Limit, Offset
from app.services import readouts
from app.services.assets import get_asset
from app.services.errors import Invalid, ServiceError, UnsupportedMediaType
from app.services.measurements import apply_measurements

router = APIRouter(prefix="/v1/assets", tags=["measurements"], responses=problem_responses(401))

NDJSON = "application/x-ndjson"
MAX_LINE_BYTES = 64 * 1024

INGEST_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/MeasurementBatch"}},
            NDJSON: {"schema": {"$ref": "#/components/schemas/MeasurementIn"},
                     "description": "One MeasurementIn JSON object per line."},
        },
    }
}


class DuplexStreamingResponse(StreamingResponse):
    """A streaming response that may read the request body while it writes.

    Starlette's ``StreamingResponse`` listens for a client disconnect by
    calling ``receive`` concurrently, which would swallow the request body we
    are still reading line by line; here the body iterator alone reads it.
    """

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        await send({"type": "http.response.start", "status": self.status_code,
                    "headers": self.raw_headers})
        async for chunk in self.body_iterator:
            data = chunk if isinstance(chunk, bytes) else chunk.encode(self.charset)
            await send({"type": "http.response.body", "body": data, "more_body": True})
        await send({"type": "http.response.body", "body": b"", "more_body": False})


def _problem(exc: ServiceError) -> dict[str, Any]:
    body: dict[str, Any] = {"type": exc.type, "title": exc.title, "status": exc.status, "detail": exc.detail}
    if exc.errors is not None:
        body["errors"] = exc.errors
    return body


def _parse_one(raw: bytes | str, loc: list[str | int]) -> MeasurementIn:
    try:
        data = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise Invalid.at(loc, f"not a JSON object: {exc}") from None
    try:
        return MeasurementIn.model_validate(data)
    except ValidationError as exc:
        errors = pydantic_errors(exc, tuple(loc))
        raise Invalid(f"invalid measurement: {errors[0]['msg']}", errors=errors) from None


def _estimate(tenant: str, asset_id: str, m: MeasurementIn, loc: list[str | int]) -> dict[str, Any]:
    result = apply_measurements(get_sessionmaker(), tenant, asset_id, [m], loc_prefix=loc)
    out = result.outcomes[0]
    return Estimate(component=out.component, cycles=out.cycles, applied=out.applied,
                    duplicate=out.duplicate, state={"id": out.component, **out.state}).model_dump(mode="json")


async def _one_line(tenant: str, asset_id: str, raw: bytes, number: int) -> bytes:
    loc: list[str | int] = ["body", "line", number]
    try:
        if len(raw) > MAX_LINE_BYTES:
            raise Invalid.at(loc, f"line longer than {MAX_LINE_BYTES} bytes")
        m = _parse_one(raw, loc)
        body = await run_in_threadpool(_estimate, tenant, asset_id, m, loc)
    except ServiceError as exc:
        body = _problem(exc)
    return (json.dumps(body) + "\n").encode()


@router.post("/{asset_id}/measurements", response_model=MeasurementsApplied,
             summary="Apply measurements: a JSON batch, or NDJSON streamed in and out",
             openapi_extra=INGEST_BODY,
             responses={200: {"content": {NDJSON: {"schema": {"$ref": "#/components/schemas/Estimate"}}}},
                        **problem_responses(404, 409, 413, 415, 422)})
async def post_measurements(asset_id: str, request: Request, tenant: TenantDep):
    media = request.headers.get("content-type", "application/json").split(";")[0].strip().lower()
    factory = get_sessionmaker()

    def check_asset() -> None:
        with factory() as session:
            get_asset(session, tenant, asset_id)

    if media == NDJSON:
        await run_in_threadpool(check_asset)

        async def lines() -> AsyncIterator[bytes]:
            buffer, number = b"", 0
            async for chunk in request.stream():
                buffer += chunk
                while b"\n" in buffer:
                    raw, buffer = buffer.split(b"\n", 1)
                    if raw.strip():
                        number += 1
                        yield await _one_line(tenant, asset_id, raw, number)
            if buffer.strip():
                yield await _one_line(tenant, asset_id, buffer, number + 1)

        return DuplexStreamingResponse(lines(), media_type=NDJSON)
    if media not in ("application/json", ""):
        raise UnsupportedMediaType(f"send application/json or {NDJSON}, not {media}")
    raw = await request.body()
    try:
        batch = MeasurementBatch.model_validate_json(raw or b"null")
    except ValidationError as exc:
        errors = pydantic_errors(exc, ("body",))
        raise Invalid(f"invalid measurements: {errors[0]['msg']}", errors=errors) from None

    def work() -> dict[str, Any]:
        # validated and serialised once, by FastAPI against response_model
        result = apply_measurements(factory, tenant, asset_id, batch.measurements)
        state = {"asset_id": asset_id,
                 "components": [{"id": cid, **block} for cid, block in result.states.items()]}
        return {"applied": result.applied, "duplicates": result.duplicates, "state": state}

    return await run_in_threadpool(work)


@router.get("/{asset_id}/measurements", response_model=MeasurementsPublic,
            summary="The raw measurements as stored, in the order applied",
            responses=problem_responses(404, 422))
def list_measurements(asset_id: str, session: SessionDep, tenant: TenantDep,
                      component: Annotated[str | None, Query()] = None,
                      limit: Limit = 100, offset: Offset = 0) -> MeasurementsPublic:
    asset = get_asset(session, tenant, asset_id)
    rows, total = readouts.asset_measurements(session, asset, component, limit, offset)
    items = [MeasurementPublic(seq=r.seq, component=r.component_id, cycles=r.cycles, value=r.value,
                               sigma_m=r.sigma_m, id=r.client_id, timestamp=r.timestamp,
                               received_at=r.received_at) for r in rows]
    return MeasurementsPublic(items=items, total=total)


@router.websocket("/{asset_id}/stream")
async def stream(websocket: WebSocket, asset_id: str,
                 api_key: Annotated[str | None, Query()] = None) -> None:
    """One measurement per message in, one estimate per message out."""
    await websocket.accept()
    try:
        tenant = resolve_tenant(websocket.headers.get("authorization"),
                                websocket.headers.get("x-api-key") or api_key)
    except Exception:  # noqa: BLE001 - any auth failure closes the socket
        await websocket.send_json({"type": "about:blank", "title": "Unauthorized", "status": 401,
                                   "detail": "A valid API key is required."})
        await websocket.close(code=1008)
        return
    try:
        await run_in_threadpool(_check_asset, tenant, asset_id)
    except ServiceError as exc:
        await websocket.send_json(_problem(exc))
        await websocket.close(code=1008)
        return
    number = 0
    try:
        while True:
            raw = await websocket.receive_text()
            number += 1
            loc: list[str | int] = ["message", number]
            try:
                m = _parse_one(raw, loc)
                body = await run_in_threadpool(_estimate, tenant, asset_id, m, loc)
            except ServiceError as exc:
                body = _problem(exc)
            await websocket.send_json(body)
    except WebSocketDisconnect:
        return


def _check_asset(tenant: str, asset_id: str) -> None:
    with get_sessionmaker()() as session:
        get_asset(session, tenant, asset_id)

