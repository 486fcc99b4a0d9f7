"""The request body limit (``MAX_BODY_BYTES``), enforced before routing (SPEC §5 limits).

An ASGI middleware rather than a route dependency, so a too-large body is refused before
any of it is parsed, whether it declares its length or arrives in chunks.

Why not the installed FastAPI's own ``FastAPI(max_body_size=...)`` (Starlette's
``RequestBodyLimitMiddleware``): it bounds memory as well, but it sits outside the application's
exception handlers and cannot exempt a media type. Measured with a 100-byte limit on a route
that reads its body: a declared 200-byte body got ``413 text/plain`` "Content Too Large", a
chunked 250-byte one ``413 application/json`` ``{"detail": "Content Too Large"}``, and a
200-byte NDJSON body a 413 too; this middleware answers the first two with the RFC 9457
problem document naming the limit (SPEC §5) and passes the NDJSON stream to its own limits.
"""

from __future__ import annotations

import json

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.api.problem_document import PROBLEM_MEDIA_TYPE, problem_body


class BodySizeLimitMiddleware:
    """Rejects a request whose declared or streamed body exceeds ``max_bytes`` (413).

    A declared ``Content-Length`` is checked up front (the server enforces it).
    A chunked body without one is read here, at most ``max_bytes`` of it, and
    replayed to the application, so memory stays bounded either way. NDJSON
    ingest is exempt: it is a stream meant to run for a long time, read line by
    line as it arrives, with limits of its own (64 KiB per line,
    ``MAX_STREAM_BYTES`` in all; :mod:`app.api.ndjson`).
    """

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        if headers.get(b"content-type", b"").split(b";")[0].strip().lower() == b"application/x-ndjson":
            await self.app(scope, receive, send)
            return
        declared = headers.get(b"content-length")
        if declared is not None:
            if declared.isdigit() and int(declared) > self.max_bytes:
                await self._reject(send)
                return
            await self.app(scope, receive, send)
            return
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                break
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_bytes:
                await self._reject(send)
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": b"".join(chunks), "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _reject(self, send: Send) -> None:
        body = json.dumps(problem_body(413, f"the request body exceeds {self.max_bytes} bytes")).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", PROBLEM_MEDIA_TYPE.encode()),
                                (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})
