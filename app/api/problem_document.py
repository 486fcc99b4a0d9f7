"""The one builder of RFC 9457 problem documents (SPEC §5).

Every problem the service sends — an HTTP error, an NDJSON line, a WebSocket
message, the body-size guard that answers before routing — is made by
:func:`problem_body`, so they all carry ``type``, ``title``, ``status`` and
``detail`` the same way. This module imports nothing of the application, so
the lowest layers (the ASGI middleware in ``app.observability``) can use it.
"""

from __future__ import annotations

from http import HTTPStatus
from typing import Any

PROBLEM_MEDIA_TYPE = "application/problem+json"


def problem_body(status: int, detail: str, *, title: str | None = None, type_: str = "about:blank",
                 errors: list[dict[str, Any]] | None = None, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """A problem document as a dict (the body of a response, an NDJSON line, a WebSocket message)."""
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
