"""RFC 9457 ``application/problem+json`` responses for every error (SPEC §5).

Every 4xx/5xx answer carries ``type``, ``title``, ``status`` and ``detail``;
validation failures add ``errors: [{"loc", "msg"}]`` naming each bad field.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request, params
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, ValidationError
from sqlalchemy import exc as sa_exc
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.api.problem_document import PROBLEM_MEDIA_TYPE, problem_body
from app.config import get_settings
from app.fram.errors import DefinitionError
from app.observability import DATABASE_UNAVAILABLE
from app.services.errors import ServiceError

VALIDATION_TYPE = "urn:resonance:problem:validation-error"

logger = logging.getLogger("app.api")


class FieldError(BaseModel):
    """One invalid field: where it is and what is wrong with it."""

    loc: list[str | int]
    msg: str


class Problem(BaseModel):
    """An RFC 9457 problem document."""

    model_config = ConfigDict(extra="allow")

    type: str = "about:blank"
    title: str
    status: int
    detail: str
    errors: list[FieldError] | None = None


@contextmanager
def located_in(*where: str | int) -> Iterator[None]:
    """Service errors raised inside are about this part of the request (``"body"``, ``"query"``):
    their field locations, relative to what the service was given, are placed under it."""
    try:
        yield
    except ServiceError as exc:
        exc.located(list(where), indexed=False)
        raise


def service_problem(exc: ServiceError) -> dict[str, Any]:
    """The problem document of a service error."""
    return problem_body(exc.status, exc.detail, title=exc.title, type_=exc.type, errors=exc.errors, extra=exc.extra)


def problem_response(status: int, detail: str, *, title: str | None = None,
                     type_: str = "about:blank", errors: list[dict[str, Any]] | None = None,
                     headers: dict[str, str] | None = None,
                     extra: dict[str, Any] | None = None) -> JSONResponse:
    """Build a problem+json response."""
    body = problem_body(status, detail, title=title, type_=type_, errors=errors, extra=extra)
    return JSONResponse(body, status_code=status, media_type=PROBLEM_MEDIA_TYPE, headers=headers)


def _jsonable_loc(loc: Any) -> list[str | int]:
    return [part if isinstance(part, (str, int)) else str(part) for part in loc]


def pydantic_errors(exc: ValidationError | RequestValidationError,
                    prefix: tuple[str | int, ...] = ()) -> list[dict[str, Any]]:
    """Flatten pydantic errors to ``[{"loc", "msg"}]``."""
    out = []
    for err in exc.errors():
        msg = str(err.get("msg", "invalid value"))
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        out.append({"loc": _jsonable_loc((*prefix, *err.get("loc", ()))), "msg": msg})
    return out


def validation_problem(errors: list[dict[str, Any]]) -> JSONResponse:
    """422 whose detail names the first five fields, each with its own message unless they share one."""
    shown = errors[:5]
    messages = {e["msg"] for e in shown}
    if len(messages) <= 1:
        fields = ", ".join(_dotted(e["loc"]) for e in shown) or "request"
        detail = f"Invalid {fields}: {shown[0]['msg'] if shown else 'invalid request'}"
    else:
        detail = "Invalid " + "; ".join(f"{_dotted(e['loc'])}: {e['msg']}" for e in shown)
    return problem_response(422, detail, title="Unprocessable Content", type_=VALIDATION_TYPE,
                            errors=errors)


def _dotted(loc: list[str | int]) -> str:
    return ".".join(str(p) for p in loc)


def allowed_methods(request: Request) -> list[str]:
    """Every method some route serves at this path (FastAPI keeps one route per
    method, so Starlette's own ``Allow`` names only the first route it met)."""
    path = request.url.path
    by_template: dict[str, set[str]] = {}
    pending = list(request.app.router.routes)
    while pending:
        route = pending.pop()
        nested = getattr(route, "original_router", None)  # an included router
        if nested is not None:
            pending.extend(nested.routes)
        elif getattr(route, "methods", None) and route.path_regex.match(path):
            by_template.setdefault(route.path, set()).update(route.methods)
    # As in OpenAPI, a literal path (/v1/systems/import) wins over a template
    # that also matches it (/v1/systems/{system_id}).
    literal = [methods for template, methods in by_template.items() if "{" not in template]
    chosen = literal or list(by_template.values())
    return sorted(set().union(*chosen))


def is_json_media(content_type: str | None) -> bool:
    """Whether a Content-Type header names JSON: ``application/json`` or ``application/…+json``.

    An absent header is not JSON. A web page can send a body without one, and with no CORS
    preflight, to a service on the reader's own machine (which runs open by default): reading
    such a body as JSON would let any page write to it.
    """
    media = (content_type or "").split(";")[0].strip().lower()
    return media == "application/json" or (media.startswith("application/") and media.endswith("+json"))


def unexpected_media_type(request: Request) -> str | None:
    """What a body sent to a JSON-body route in another media type (or none) was sent as, else None.

    ``curl -d @file`` without ``-H content-type`` sends form encoding; the route then fails
    to read its JSON body, and the caller should hear why (415) rather than a field list.
    """
    route = request.scope.get("route")
    body = getattr(route, "body_field", None)
    if body is None or isinstance(body.field_info, params.Form):  # no body, or a form (multipart) one
        return None
    content_type = request.headers.get("content-type")
    if is_json_media(content_type):
        return None
    return (content_type or "").split(";")[0].strip() or "no Content-Type"


def install_problem_handlers(app: FastAPI) -> None:
    """Register the handlers that turn every error into problem+json."""

    @app.exception_handler(RequestValidationError)
    async def _request_validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        media = unexpected_media_type(request)
        if media is not None:
            return problem_response(415, f"send the body as application/json (Content-Type), not {media}",
                                    title="Unsupported Media Type")
        return validation_problem(pydantic_errors(exc))

    @app.exception_handler(DefinitionError)
    async def _definition(_: Request, exc: DefinitionError) -> JSONResponse:
        errors = [{"loc": ["body", *_jsonable_loc(e["loc"])], "msg": e["msg"]} for e in exc.errors]
        return validation_problem(errors)

    @app.exception_handler(ServiceError)
    async def _service(_: Request, exc: ServiceError) -> JSONResponse:
        return JSONResponse(service_problem(exc), status_code=exc.status, media_type=PROBLEM_MEDIA_TYPE,
                            headers=exc.headers or None)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if exc.status_code == 400 and isinstance(exc.__cause__, RecursionError):
            # FastAPI's body parsing turns a JSON document nested past Python's recursion limit into a
            # bare 400; it is a body that cannot be decoded, like malformed JSON (a 422 at "body")
            return validation_problem([{"loc": ["body"], "msg": "JSON nested too deeply to decode"}])
        if exc.status_code == 400 and isinstance(exc.__cause__, UnicodeDecodeError):
            # likewise a body that is not UTF-8 (JSON is UTF-8 text, RFC 8259 §8.1)
            return validation_problem([{"loc": ["body"], "msg": f"not UTF-8 text: {exc.__cause__.reason} "
                                                                 f"at byte {exc.__cause__.start}"}])
        detail = exc.detail if isinstance(exc.detail, str) else HTTPStatus(exc.status_code).phrase
        headers = dict(getattr(exc, "headers", None) or {})
        if exc.status_code == 405:
            headers["Allow"] = ", ".join(allowed_methods(request))
        return problem_response(exc.status_code, detail, headers=headers or None)

    for kind in DATABASE_OUTAGES:
        @app.exception_handler(kind)
        async def _outage(request: Request, exc: Exception) -> JSONResponse:
            return outage_response(request, exc)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        if is_database_outage(exc):  # raised as the cause of another error
            return outage_response(request, exc)
        logger.exception("unhandled error on %s %s", request.method, request.url.path)
        return problem_response(500, "An unexpected error occurred; it has been logged.")


def _driver_outages() -> tuple[type[Exception], ...]:
    """The DB-API errors that mean "the database cannot be used now" (the write path runs
    statements on the driver's cursor, so they arrive unwrapped too)."""
    import sqlite3

    kinds: list[type[Exception]] = [sqlite3.OperationalError]
    try:
        import psycopg
    except ImportError:  # pragma: no cover - PostgreSQL support is optional
        pass
    else:
        kinds.append(psycopg.OperationalError)
    return tuple(kinds)


#: SQLAlchemy's errors for an unreachable or unusable database (connection refused, lock,
#: pool timeout, read-only or full disk), and the drivers' own.
DATABASE_OUTAGES: tuple[type[Exception], ...] = (
    sa_exc.OperationalError, sa_exc.InterfaceError, sa_exc.TimeoutError, *_driver_outages())
#: A failure is logged at most once in this many seconds; the rest are counted.
OUTAGE_LOG_INTERVAL_S = 60.0
_outage_logged_at = [-math.inf]


def is_database_outage(exc: BaseException | None) -> bool:
    """Whether ``exc``, or an error it was raised from, is a database outage."""
    seen = 0
    while exc is not None and seen < 8:
        if isinstance(exc, DATABASE_OUTAGES):
            return True
        exc, seen = exc.__cause__ or exc.__context__, seen + 1
    return False


def outage_problem(exc: BaseException) -> dict[str, Any]:
    """The 503 problem of a database outage; logged once per OUTAGE_LOG_INTERVAL_S and counted."""
    DATABASE_UNAVAILABLE.inc()
    now = time.monotonic()
    if now - _outage_logged_at[0] >= OUTAGE_LOG_INTERVAL_S:
        _outage_logged_at[0] = now
        logger.warning("database unavailable (%s: %s); answering 503 until it is back (logged once a minute, "
                       "counted in resonance_database_unavailable_total)", type(exc).__name__, str(exc)[:200])
    return problem_body(503, "The database cannot be used right now; nothing of this request was stored. "
                             "Retry after the time in Retry-After.", title="Service Unavailable",
                        type_="urn:resonance:problem:database-unavailable")


def outage_response(_: Request | None, exc: BaseException) -> JSONResponse:
    retry = str(get_settings().outage_retry_after_s)
    return JSONResponse(outage_problem(exc), status_code=503, media_type=PROBLEM_MEDIA_TYPE,
                        headers={"Retry-After": retry})


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries declaring problem+json for each status."""
    return {
        status: {
            "model": Problem,
            "description": HTTPStatus(status).phrase,
            "content": {PROBLEM_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/Problem"}}},
        }
        for status in statuses
    }
