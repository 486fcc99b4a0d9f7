"""``/v1/assets/{id}/measurements`` and ``/stream``: measurements in, estimates out (SPEC §5).

* ``application/json`` — a batch, applied all-or-nothing; one answer.
* ``application/x-ndjson`` — one measurement per line, applied as each line
  arrives; one estimate (or problem) per line streams back. Each line is its
  own transaction, so what was acknowledged stays applied if the stream breaks.
* WebSocket ``/stream`` — one measurement per message, one estimate or
  problem per message; errors do not close the socket.

A JSON batch is the service's most frequent request, and FastAPI's per-route
work around it (route matching through the included routers, dependency
resolution, the endpoint wrapper, the response model) was 0.4–0.7 ms of a small
one's 2.9–3.3 ms of CPU (docs/sessions.md, "Speed and its limits"). The application
therefore puts :class:`JsonBatchRoute` in front of its routes: it answers JSON
batches with the same function as the documented route below
(:func:`apply_json_batch`), raising the same errors for the same problem
handlers; NDJSON, other media types and other methods fall through to the
route.
"""

from __future__ import annotations

import json
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, FastAPI, Path, Query, Request, Response, WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse
from pydantic import TypeAdapter, ValidationError
from starlette._utils import get_route_path  # the router's own reading of the path (root_path aside)
from starlette.datastructures import Headers
from starlette.requests import ClientDisconnect
from starlette.routing import BaseRoute, Match, NoMatchFound, compile_path
from starlette.types import Message, Receive, Scope, Send

from app.api.deps import CallerDep, SessionDep, TenantDep, database, resolve_tenant, session_factory
from app.api.ndjson import STOPPING, STREAM_LIMIT, Cut, body_lines
from app.api.openapi_extras import operation_id
from app.api.problems import (
    DATABASE_OUTAGES,
    is_json_media,
    located_in,
    outage_problem,
    problem_body,
    problem_responses,
    pydantic_errors,
    service_problem,
)
from app.api.stopping import server_stopping
from app.config import get_settings
from app.schemas.common import Limit, Offset
from app.schemas.corrections import (
    MeasurementChanged,
    MeasurementChangesPublic,
    MeasurementCorrection,
)
from app.schemas.measurements import (
    MAX_SEQ,
    Estimate,
    MeasurementBatch,
    MeasurementIn,
    MeasurementsApplied,
    MeasurementsPublic,
)
from app.services import readouts
from app.services.assets import get_asset
from app.services.corrections import change_measurement, change_public, measurement_changes
from app.services.errors import Invalid, ServiceError, UnsupportedMediaType
from app.services.life_records import asset_renewals, life_at, renewal_starts
from app.services.measurements import apply_measurements, measurement_public

router = APIRouter(prefix="/v1/assets", tags=["measurements"], responses=problem_responses(401),
                   generate_unique_id_function=operation_id)

NDJSON = "application/x-ndjson"
MAX_LINE_BYTES = 64 * 1024
INGEST_PATH = "/v1/assets/{asset_id}/measurements"
_APPLIED = TypeAdapter(MeasurementsApplied)
#: A stored measurement's ``seq`` (1, 2, … in the order applied): an int64 of the database.
Seq = Annotated[int, Path(ge=1, le=MAX_SEQ, description="The measurement's seq (1, 2, … in the order applied).")]

INGEST_BODY = {
    "requestBody": {
        "required": True,
        "description": f"A MeasurementBatch as application/json, or {NDJSON}: one MeasurementIn JSON object per line.",
        "content": {
            "application/json": {"schema": {"$ref": "#/components/schemas/MeasurementBatch"}},
            NDJSON: {"schema": {"$ref": "#/components/schemas/MeasurementIn"}},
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
            data = chunk.encode(self.charset) if isinstance(chunk, str) else chunk
            await send({"type": "http.response.body", "body": data, "more_body": True})
        await send({"type": "http.response.body", "body": b"", "more_body": False})


def _parse_one(raw: bytes | str, loc: list[str | int]) -> MeasurementIn:
    """One line or message as a measurement; any that cannot be read is a 422 at ``loc``."""
    try:
        data = json.loads(raw.decode("utf-8") if isinstance(raw, bytes) else raw)
    except UnicodeDecodeError:  # NDJSON is UTF-8 (json.loads alone would guess UTF-16 or -32 from bytes)
        raise Invalid.at(loc, "not UTF-8 text") from None
    except ValueError as exc:
        raise Invalid.at(loc, f"not a JSON object: {exc}") from None
    except RecursionError:  # the decoder's recursion past Python's limit: a problem for this line alone
        raise Invalid.at(loc, "JSON nested too deeply to decode") from None
    try:
        return MeasurementIn.model_validate(data)
    except ValidationError as exc:
        errors = pydantic_errors(exc, tuple(loc))
        raise Invalid(f"invalid measurement: {errors[0]['msg']}", errors=errors) from None


def _estimate(tenant: str, asset_id: str, m: MeasurementIn, loc: list[str | int]) -> dict[str, Any]:
    try:
        result = apply_measurements(database(), tenant, asset_id, [m])
    except ServiceError as exc:
        raise exc.located(loc, indexed=False) from None
    out = result.outcomes[0]
    return Estimate(component=out.component, cycles=out.cycles, applied=out.applied,
                    duplicate=out.duplicate, state={"id": out.component, **out.state}).model_dump(mode="json")


async def _one_line(tenant: str, asset_id: str, raw: bytes | Cut, number: int) -> bytes:
    loc: list[str | int] = ["body", "line", number]
    try:
        if isinstance(raw, Cut):  # a line past the limit: skipped to its newline, never held whole
            raise Invalid.at(loc, f"line longer than {MAX_LINE_BYTES} bytes")
        m = _parse_one(raw, loc)
        body = await run_in_threadpool(_estimate, tenant, asset_id, m, loc)
    except ServiceError as exc:
        body = service_problem(exc)
    except DATABASE_OUTAGES as exc:  # this line is not stored; the stream goes on
        body = outage_problem(exc)
    return (json.dumps(body) + "\n").encode()


def media_type(content_type: str | None) -> str:
    """The media type of a Content-Type header, lower case; empty when the header is absent."""
    return (content_type or "").split(";")[0].strip().lower()


def apply_json_batch(tenant: str, asset_id: str, raw: bytes) -> bytes:
    """A JSON batch body applied all-or-nothing; the :class:`MeasurementsApplied` answer as JSON.

    Runs in a worker thread, so parsing, the estimator work and the serialisation all stay off
    the event loop. The answer is validated against its model and serialised as FastAPI would
    for the route's ``response_model``.
    """
    try:
        batch = MeasurementBatch.model_validate_json(raw or b"null")
    except ValidationError as exc:
        errors = pydantic_errors(exc, ("body",))
        raise Invalid(f"invalid measurements: {errors[0]['msg']}", errors=errors) from None
    try:
        result = apply_measurements(database(), tenant, asset_id, batch.measurements)
    except ServiceError as exc:
        raise exc.located(["body", "measurements"]) from None
    state = {"asset_id": asset_id,
             "components": [{"id": cid, **block} for cid, block in result.states.items()]}
    answer = {"applied": result.applied, "duplicates": result.duplicates, "state": state}
    return _APPLIED.dump_json(_APPLIED.validate_python(answer))


@router.post("/{asset_id}/measurements", response_model=MeasurementsApplied,
             summary="Apply measurements: a JSON batch, or NDJSON streamed in and out",
             openapi_extra=INGEST_BODY,
             responses={200: {"content": {NDJSON: {"schema": {"$ref": "#/components/schemas/Estimate"}}}},
                        **problem_responses(404, 409, 413, 415, 422)})
async def post_measurements(asset_id: str, request: Request, tenant: TenantDep):
    # In the application a JSON batch is answered by JsonBatchRoute before it gets here.
    media = media_type(request.headers.get("content-type"))
    if is_json_media(media):
        body = await run_in_threadpool(apply_json_batch, tenant, asset_id, await request.body())
        return Response(body, media_type="application/json")
    if media != NDJSON:  # a body without a Content-Type is never read (docs/security.md)
        raise UnsupportedMediaType(f"send application/json or {NDJSON}, not {media or 'no Content-Type'}")
    await run_in_threadpool(_check_asset, tenant, asset_id)

    max_stream_bytes = get_settings().max_stream_bytes

    async def lines() -> AsyncIterator[bytes]:
        number = 0
        try:
            async for raw in body_lines(request.receive, max_line_bytes=MAX_LINE_BYTES,
                                        max_stream_bytes=max_stream_bytes, stopping=server_stopping):
                if raw is STREAM_LIMIT or raw is STOPPING:
                    yield _end_of_stream(raw, max_stream_bytes)
                    return
                if isinstance(raw, bytes) and not raw.strip():
                    continue
                number += 1
                yield await _one_line(tenant, asset_id, raw, number)
        except ClientDisconnect:  # the lines answered so far were applied; the rest never came
            return

    return DuplexStreamingResponse(lines(), media_type=NDJSON)


def _end_of_stream(cut: Cut, max_stream_bytes: int) -> bytes:
    """The last line of a stream cut short: what was answered before it stays applied."""
    if cut is STREAM_LIMIT:
        body = problem_body(413, f"the stream exceeds MAX_STREAM_BYTES ({max_stream_bytes} bytes): the lines "
                                 "answered before this one were applied, the rest was not read",
                            extra={"limit": "MAX_STREAM_BYTES", "max_bytes": max_stream_bytes})
    else:
        body = problem_body(503, "the service is stopping: the lines answered before this one were applied; "
                                 "send the rest again")
    return (json.dumps(body) + "\n").encode()


class JsonBatchRoute(BaseRoute):
    """``POST /v1/assets/{asset_id}/measurements`` with a JSON body, answered ahead of the router.

    Matches only that method, path and media type (anything else there goes on to
    :func:`post_measurements`); the caller's tenant comes from the same headers, by
    :func:`resolve_tenant`, and the answer from :func:`apply_json_batch`. Put first in
    the application's routes by :func:`install_json_batch_route`.
    """

    path = path_format = INGEST_PATH  # the route template, as metrics and telemetry label it

    def __init__(self) -> None:
        self.path_regex, _, self.param_convertors = compile_path(INGEST_PATH)

    def matches(self, scope: Scope) -> tuple[Match, Scope]:
        if scope["type"] != "http" or scope["method"] != "POST":
            return Match.NONE, {}
        found = self.path_regex.match(get_route_path(scope))
        if found is None or not is_json_media(Headers(scope=scope).get("content-type")):
            return Match.NONE, {}
        params = {k: self.param_convertors[k].convert(v) for k, v in found.groupdict().items()}
        return Match.FULL, {"route": self, "path_params": params}

    def url_path_for(self, name: str, /, **path_params: Any) -> Any:
        raise NoMatchFound(name, path_params)  # url_for names the documented route

    async def handle(self, scope: Scope, receive: Receive, send: Send) -> None:
        request = Request(scope, receive)
        tenant = resolve_tenant(request.headers.get("authorization"), request.headers.get("x-api-key"))
        body = await run_in_threadpool(apply_json_batch, tenant, request.path_params["asset_id"],
                                       await request.body())
        await Response(body, media_type="application/json")(scope, receive, send)


def install_json_batch_route(app: FastAPI) -> None:
    """Put :class:`JsonBatchRoute` before every other route of ``app``."""
    app.router.routes.insert(0, JsonBatchRoute())


@router.get("/{asset_id}/measurements", response_model=MeasurementsPublic,
            summary="The raw measurements as stored, in the order applied",
            responses=problem_responses(404, 422))
def list_measurements(asset_id: str, session: SessionDep, tenant: TenantDep,
                      component: Annotated[str | None, Query()] = None,
                      include_retracted: Annotated[bool, Query(description="list retracted measurements too")] = False,
                      life: Annotated[int | None, Query(ge=1, le=MAX_SEQ, description="Only this life's "
                                                        "readings (SPEC §8.2).")] = None,
                      limit: Limit = 100, offset: Offset = 0) -> MeasurementsPublic:
    asset = get_asset(session, tenant, asset_id)
    rows, total = readouts.asset_measurements(session, asset, component, limit, offset, include_retracted, life)
    renewals = asset_renewals(session, asset_id)
    starts = {c.id: renewal_starts(renewals, c.id) for c in asset.components}
    return MeasurementsPublic(items=[measurement_public(r).model_copy(
        update={"life": life_at(starts[r.component_id], r.cycles)}) for r in rows], total=total)


@router.get("/{asset_id}/measurement-changes", response_model=MeasurementChangesPublic,
            summary="The audit records of retracted and corrected measurements, oldest first",
            responses=problem_responses(404, 422))
def list_measurement_changes(asset_id: str, session: SessionDep, tenant: TenantDep,
                             limit: Limit = 100, offset: Offset = 0) -> MeasurementChangesPublic:
    rows, total = measurement_changes(session, tenant, asset_id, limit, offset)
    return MeasurementChangesPublic(items=[change_public(r) for r in rows], total=total)


def _changed(asset_id: str, change) -> MeasurementChanged:
    state = {"id": change.measurement.component_id, **change.state}
    return MeasurementChanged(measurement=measurement_public(change.measurement), change=change_public(change.record),
                              state=state)


@router.delete("/{asset_id}/measurements/{seq}", response_model=MeasurementChanged,
               summary="Retract a stored measurement and rebuild its component's session without it",
               responses=problem_responses(404, 409, 422))
async def retract_measurement(asset_id: str, seq: Seq, caller: CallerDep) -> MeasurementChanged:
    change = await run_in_threadpool(change_measurement, database(), caller.tenant, caller.key_name,
                                     asset_id, seq, "retract")
    return _changed(asset_id, change)


@router.patch("/{asset_id}/measurements/{seq}", response_model=MeasurementChanged,
              summary="Correct a stored measurement's value or sigma_m and rebuild its component's session",
              responses=problem_responses(400, 404, 409, 413, 422))
async def correct_measurement(asset_id: str, seq: Seq, body: MeasurementCorrection,
                              caller: CallerDep) -> MeasurementChanged:
    with located_in("body"):
        change = await run_in_threadpool(change_measurement, database(), caller.tenant, caller.key_name,
                                         asset_id, seq, "correct", body.value, body.sigma_m, body.force)
    return _changed(asset_id, change)


@router.websocket("/{asset_id}/stream")
async def stream(websocket: WebSocket, asset_id: str,
                 api_key: Annotated[str | None, Query()] = None) -> None:
    """One measurement per message in, one estimate per message out."""
    await websocket.accept()
    try:
        tenant = resolve_tenant(websocket.headers.get("authorization"),
                                websocket.headers.get("x-api-key") or api_key)
    except Exception:  # noqa: BLE001 - any auth failure closes the socket
        await websocket.send_json(problem_body(401, "A valid API key is required."))
        await websocket.close(code=1008)
        return
    try:
        await run_in_threadpool(_check_asset, tenant, asset_id)
    except ServiceError as exc:
        await websocket.send_json(service_problem(exc))
        await websocket.close(code=1008)
        return
    except DATABASE_OUTAGES as exc:  # 1013: try again later
        await websocket.send_json(outage_problem(exc))
        await websocket.close(code=1013)
        return
    number = 0
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            number += 1
            loc: list[str | int] = ["message", number]
            try:
                m = _parse_one(_message_text(message, loc), loc)
                body = await run_in_threadpool(_estimate, tenant, asset_id, m, loc)
            except ServiceError as exc:
                body = service_problem(exc)
            except DATABASE_OUTAGES as exc:
                body = outage_problem(exc)
            await websocket.send_json(body)
    except WebSocketDisconnect:
        return


def _message_text(message: Message, loc: list[str | int]) -> str:
    """A WebSocket message's text: a text message's, or a binary message's read as UTF-8.

    The NDJSON line limit applies, in characters of a text message or bytes of a binary one.
    """
    text, data = message.get("text"), message.get("bytes")
    if text is None:
        if data is None:
            raise Invalid.at(loc, "an empty message")
        if len(data) > MAX_LINE_BYTES:
            raise Invalid.at(loc, f"message longer than {MAX_LINE_BYTES} bytes")
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError:
            raise Invalid.at(loc, "not UTF-8 text") from None
    if len(text) > MAX_LINE_BYTES:
        raise Invalid.at(loc, f"message longer than {MAX_LINE_BYTES} characters")
    return text


def _check_asset(tenant: str, asset_id: str) -> None:
    with session_factory()() as session:
        get_asset(session, tenant, asset_id)

