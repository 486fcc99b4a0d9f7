"""``/docs`` (Swagger UI) and ``/redoc`` (ReDoc) on assets served by the service itself.

FastAPI's own pages load Swagger UI, ReDoc, a favicon and Google Fonts from CDNs, which a
plant network or a laptop offline cannot reach. These are the same pages
(``get_swagger_ui_html``, ``get_redoc_html``) pointed at the copies under
``app/static/vendor/`` (the npm distributions ``swagger-ui-dist`` and ``redoc``, with their
licences; ``make vendor-docs`` replaces them), served at ``/ui/static/vendor/``, and at the
dashboard's favicon, without web fonts.

Each page carries a Content-Security-Policy that lets it load from the service alone: so
nothing leaves the browser for another host even where one could be reached (ReDoc's
sidebar shows a logo from its vendor's CDN; blocked, the image hides itself). Swagger UI's
page starts it with an inline script, allowed by its hash and no other; both need inline
styles (they are React applications that style their elements).
"""

from __future__ import annotations

import base64
import hashlib
import re

from fastapi import FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse

VENDOR = "/ui/static/vendor"
SWAGGER_JS = f"{VENDOR}/swagger-ui/swagger-ui-bundle.js"
SWAGGER_CSS = f"{VENDOR}/swagger-ui/swagger-ui.css"
REDOC_JS = f"{VENDOR}/redoc/redoc.standalone.js"
FAVICON = "/ui/static/favicon.svg"
_INLINE_SCRIPT = re.compile(rb"<script>(.*?)</script>", re.DOTALL)
_COMMON_POLICY = ("default-src 'none'", "style-src 'self' 'unsafe-inline'", "img-src 'self' data:",
                  "connect-src 'self'", "base-uri 'none'", "form-action 'self'", "frame-ancestors 'none'")


def with_policy(page: HTMLResponse, *sources: str) -> HTMLResponse:
    """``page`` with a Content-Security-Policy allowing the service's own files, ``sources``
    (more directives) and each inline script of the page by its SHA-256."""
    hashes = [f"'sha256-{base64.b64encode(hashlib.sha256(body).digest()).decode()}'"
              for body in _INLINE_SCRIPT.findall(bytes(page.body))]
    script_src = " ".join(["script-src 'self'", *hashes])
    page.headers["Content-Security-Policy"] = "; ".join([script_src, *_COMMON_POLICY, *sources])
    page.headers["X-Content-Type-Options"] = "nosniff"
    page.headers["Referrer-Policy"] = "same-origin"
    return page


def install_docs(app: FastAPI, docs_url: str = "/docs", redoc_url: str = "/redoc") -> None:
    """Serve Swagger UI at ``docs_url`` and ReDoc at ``redoc_url`` for an app built with
    ``docs_url=None, redoc_url=None`` (so FastAPI does not add its CDN-loading pages)."""
    if app.openapi_url is None:
        raise ValueError("the application has no OpenAPI document to show")
    openapi_url = app.openapi_url

    def root(request: Request) -> str:
        return str(request.scope.get("root_path", "")).rstrip("/")

    async def swagger_ui(request: Request) -> HTMLResponse:
        base = root(request)
        return with_policy(get_swagger_ui_html(
            openapi_url=base + openapi_url, title=f"{app.title} - Swagger UI", swagger_js_url=base + SWAGGER_JS,
            swagger_css_url=base + SWAGGER_CSS, swagger_favicon_url=base + FAVICON,
            swagger_ui_parameters=app.swagger_ui_parameters))

    async def redoc(request: Request) -> HTMLResponse:
        base = root(request)
        return with_policy(get_redoc_html(
            openapi_url=base + openapi_url, title=f"{app.title} - ReDoc", redoc_js_url=base + REDOC_JS,
            redoc_favicon_url=base + FAVICON, with_google_fonts=False),
            "worker-src blob:")  # its search index runs in a worker made from a blob

    app.add_route(docs_url, swagger_ui, include_in_schema=False)
    app.add_route(redoc_url, redoc, include_in_schema=False)
