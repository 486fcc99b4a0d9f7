"""Whether the server running this application has been asked to stop (docs/serving.md).

uvicorn's graceful shutdown waits for every open response to end, so a response that may
run for a long time (an events stream, an NDJSON measurement stream) asks this between
its steps and ends by itself; a request still running when the grace period ends is
cancelled by uvicorn and answered 503 here.
"""

from __future__ import annotations

import asyncio
import json
import signal

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.api.problem_document import PROBLEM_MEDIA_TYPE, problem_body


def server_stopping() -> bool:
    """True once the uvicorn server running this app has been asked to stop.

    The server is found, read-only, through the SIGTERM handler it installs (its bound
    ``handle_exit``); under any other server, or none, this is False.
    """
    server = getattr(signal.getsignal(signal.SIGTERM), "__self__", None)
    return bool(getattr(server, "should_exit", False))


class StopCancellationMiddleware:
    """Answers 503 for a request that the stopping server cancelled, instead of uvicorn's 500.

    uvicorn cancels the requests still running when its grace period ends; the client of
    one that had not started its answer gets a problem document saying the service is
    stopping (and to retry), and the cancellation ends there rather than being logged as an
    error of the application. Work a cancelled request left in a thread goes on until the
    process exits (docs/serving.md).
    """

    def __init__(self, app: ASGIApp, retry_after_s: int) -> None:
        self.app = app
        self.retry_after_s = retry_after_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def watch(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, watch)
        except asyncio.CancelledError:
            if not server_stopping():
                raise
            if not started:
                body = json.dumps(problem_body(503, "the service is stopping: send the request again")).encode()
                await send({"type": "http.response.start", "status": 503,
                            "headers": [(b"content-type", PROBLEM_MEDIA_TYPE.encode()),
                                        (b"content-length", str(len(body)).encode()),
                                        (b"retry-after", str(self.retry_after_s).encode()),
                                        (b"connection", b"close")]})
                await send({"type": "http.response.body", "body": body})
