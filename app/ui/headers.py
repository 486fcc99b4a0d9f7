"""Security headers on every ``/ui/`` response: pages, fragments, the events stream, static files.

The dashboard runs no inline script and no inline style (its data rides in
``<script type="application/json">`` blocks, which are never executed, and its scripts
and stylesheet are files under ``/ui/static/``), so its Content-Security-Policy allows
only the service's own origin and nothing else: no plug-ins, no ``<base>``, forms posting
only here, and no framing (``frame-ancestors 'none'``, against click-jacking).
"""

from __future__ import annotations

from starlette.types import ASGIApp, Message, Receive, Scope, Send

CONTENT_SECURITY_POLICY = "; ".join((
    "default-src 'none'",
    "script-src 'self'",
    "style-src 'self'",
    "img-src 'self'",
    "connect-src 'self'",
    "form-action 'self'",
    "base-uri 'none'",
    "frame-ancestors 'none'",
))
UI_HEADERS: tuple[tuple[bytes, bytes], ...] = (
    (b"content-security-policy", CONTENT_SECURITY_POLICY.encode()),
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"same-origin"),
    (b"x-frame-options", b"DENY"),  # frame-ancestors for browsers that predate it
)
UI_PREFIX = "/ui"


class UiSecurityHeadersMiddleware:
    """Adds :data:`UI_HEADERS` to the responses of paths under ``/ui``; other paths pass untouched."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path", "") if scope["type"] == "http" else ""
        if not (path == UI_PREFIX or path.startswith(UI_PREFIX + "/")):
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                names = {name.lower() for name, _ in message.get("headers", [])}
                message["headers"] = [*message.get("headers", []),
                                      *(h for h in UI_HEADERS if h[0] not in names)]
            await send(message)

        await self.app(scope, receive, send_with_headers)
