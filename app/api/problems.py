"""RFC 9457 ``application/problem+json`` responses for every error (SPEC §5).

Every 4xx/5xx answer carries ``type``, ``title``, ``status`` and ``detail``;
validation failures add ``errors: [{"loc", "msg"}]`` naming each bad field.
"""

from __future__ import annotations

import logging
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.fram.errors import DefinitionError
from app.services.errors import ServiceError

PROBLEM_MEDIA_TYPE = "application/problem+json"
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


def problem_body(status: int, detail: str, *, title: str | None = None, type_: str = "about:blank",
                 errors: list[dict[str, Any]] | None = None, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """A problem document as a dict (the body of :func:`problem_response`, an NDJSON line, a WebSocket message)."""
    body: dict[str, Any] = {
        "type": type_,
        "title": title or HTTPStatus(status).phrase,
        "status": status,
        "detail": detail,
    }
    if errors is not None:
        body["errors"] = errors
    if extra:
        body.update(extra)
    return body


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
    fields = ", ".join(".".join(str(p) for p in e["loc"]) for e in errors[:5]) or "request"
    first = errors[0]["msg"] if errors else "invalid request"
    detail = f"Invalid {fields}: {first}"
    return problem_response(422, detail, title="Unprocessable Content", type_=VALIDATION_TYPE,
                            errors=errors)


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


def install_problem_handlers(app: FastAPI) -> None:
    """Register the handlers that turn every error into problem+json."""

    @app.exception_handler(RequestValidationError)
    async def _request_validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        return validation_problem(pydantic_errors(exc))

    @app.exception_handler(DefinitionError)
    async def _definition(_: Request, exc: DefinitionError) -> JSONResponse:
        errors = [{"loc": ["body", *_jsonable_loc(e["loc"])], "msg": e["msg"]} for e in exc.errors]
        return validation_problem(errors)

    @app.exception_handler(ServiceError)
    async def _service(_: Request, exc: ServiceError) -> JSONResponse:
        return JSONResponse(service_problem(exc), status_code=exc.status, media_type=PROBLEM_MEDIA_TYPE)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = exc.detail if isinstance(exc.detail, str) else HTTPStatus(exc.status_code).phrase
        headers = dict(getattr(exc, "headers", None) or {})
        if exc.status_code == 405:
            headers["Allow"] = ", ".join(allowed_methods(request))
        return problem_response(exc.status_code, detail, headers=headers or None)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        logger.exception("unhandled error on %s %s", request.method, request.url.path)
        return problem_response(500, "An unexpected error occurred; it has been logged.")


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
