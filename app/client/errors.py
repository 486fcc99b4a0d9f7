"""The client's exceptions: one for every answer the service refused, one for a service out of reach."""

from __future__ import annotations

from http import HTTPStatus
from typing import Any

import httpx

PROBLEM_MEDIA_TYPE = "application/problem+json"


class ResonanceClientError(Exception):
    """Base class of everything :mod:`app.client` raises on purpose."""


class ResonanceError(ResonanceClientError):
    """The service answered with an error (4xx or 5xx): its RFC 9457 problem document.

    ``status``, ``title``, ``detail`` and ``type`` are the document's members, ``errors``
    its field errors (``[{"loc": [...], "msg": "..."}]``, empty when it has none), and
    ``problem`` the whole document as a dict, so members such as ``reading`` (a refused
    reading, docs/estimation.md) are there too. An error answer that is not problem+json
    (a proxy's HTML page, say) is turned into a document with the body's text as detail.
    """

    def __init__(self, problem: dict[str, Any], *, response: httpx.Response | None = None) -> None:
        self.problem: dict[str, Any] = dict(problem)
        self.status: int = int(self.problem.get("status") or (response.status_code if response else 0))
        try:
            phrase = HTTPStatus(self.status).phrase
        except ValueError:
            phrase = "Error"
        self.title: str = str(self.problem.get("title") or phrase)
        self.detail: str = str(self.problem.get("detail") or "")
        self.type: str = str(self.problem.get("type") or "about:blank")
        raw_errors = self.problem.get("errors") or []
        self.errors: list[dict[str, Any]] = [e for e in raw_errors if isinstance(e, dict)]
        self.response = response
        super().__init__(f"{self.status} {self.title}: {self.detail}" if self.detail else f"{self.status} {self.title}")

    @property
    def reading(self) -> dict[str, Any] | None:
        """Why a reading was refused (``verdict``, ``limit_m`` or ``predicted``), when it was."""
        value = self.problem.get("reading")
        return value if isinstance(value, dict) else None

    @property
    def is_conflict(self) -> bool:
        return self.status == 409

    @classmethod
    def from_response(cls, response: httpx.Response) -> ResonanceError:
        """The exception for an error answer, whatever its body."""
        body: Any = None
        try:
            body = response.json()
        except ValueError:
            pass
        if not isinstance(body, dict) or "status" not in body and "title" not in body:
            text = response.text.strip()[:2000] if body is None else str(body)[:2000]
            body = {"type": "about:blank", "status": response.status_code,
                    "title": response.reason_phrase or "", "detail": text}
        body.setdefault("status", response.status_code)
        return cls(body, response=response)

    def describe(self) -> str:
        """One readable paragraph: status and title, detail, one line per field error."""
        lines = [f"HTTP {self.status}: {self.title}"]
        if self.detail:
            lines.append(self.detail)
        for err in self.errors:
            loc = ".".join(str(p) for p in err.get("loc", []))
            msg = err.get("msg", err)
            lines.append(f"  {loc}: {msg}" if loc else f"  {msg}")
        return "\n".join(lines)


class ResonanceConnectionError(ResonanceClientError):
    """The service could not be reached (or the connection broke) and no retry was left or allowed."""

    def __init__(self, url: str, cause: Exception, attempts: int) -> None:
        self.url, self.cause, self.attempts = url, cause, attempts
        tries = f" after {attempts} attempts" if attempts > 1 else ""
        super().__init__(f"request to {url} failed{tries}: {cause or type(cause).__name__}")


class UnexpectedAnswer(ResonanceClientError, ValueError):
    """A success answer that does not read as the model openapi/openapi.json declares for it
    (a client older or newer than the service, or something else answering at that URL)."""

    def __init__(self, model: str, cause: Exception) -> None:
        self.model, self.cause = model, cause
        super().__init__(f"the answer does not read as {model}: {cause}")


class WebSocketUnavailable(ResonanceClientError):
    """The optional ``websockets`` package is not installed."""
