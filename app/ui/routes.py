"""``/ui/``: the dashboard (HTML pages, a fragment, a server-sent-events stream, static files).

None of these routes is part of the API contract: they are left out of the OpenAPI
document. Tenancy is the API's: with ``PHM_API_KEYS`` set, a page request from a browser
carries no key (the key lives in the browser's ``sessionStorage``), so the server sends a
shell and the page fetches its data with the key; a request that does carry a key (or
any request in open mode) gets the content, and a 404 page for an id the tenant does not
own.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from pathlib import Path
from urllib.parse import parse_qs, quote

from fastapi import APIRouter, FastAPI, HTTPException, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import EventSourceResponse, HTMLResponse, RedirectResponse, Response
from fastapi.sse import format_sse_event
from fastapi.staticfiles import StaticFiles
from starlette.types import Scope

from app import __version__
from app.api.deps import resolve_tenant
from app.api.stopping import server_stopping
from app.config import get_settings
from app.services import dashboard
from app.services.errors import NotFound
from app.ui.headers import UiSecurityHeadersMiddleware
from app.ui.page_cache import PageCache
from app.ui.pages.alerts import alerts_body
from app.ui.pages.asset import LISTED_LOAD_RECORDS, asset_body, duty_panels
from app.ui.pages.bound_assets import with_assets
from app.ui.pages.fleet import fleet_fit_body
from app.ui.pages.lives import ComponentLives
from app.ui.pages.overview import fleet_body
from app.ui.pages.revisions import LISTED_REVISIONS, RevisionEntry, Shown, revision_picker, with_picker
from app.ui.pages.shell import loading_body, not_found_body, page
from app.ui.pages.system_content import system_content

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"

#: how often the events stream looks at the asset's version, and how long one stream lives
#: (the browser reconnects by itself, so a stream never pins a worker for ever)
POLL_SECONDS = 0.5
STREAM_SECONDS = 300.0
HEARTBEAT_SECONDS = 15.0
#: how long the browser waits before it reads a stream again (the SSE ``retry`` field, in ms)
RETRY_MS = 1500

router = APIRouter(prefix="/ui", include_in_schema=False)

NO_STORE = {"Cache-Control": "no-store"}

#: each stored system's page content, rendered once per revision (and per drawing limits)
SYSTEM_PAGES = PageCache()
#: a system not drawn still names each function's neighbours up to this many couplings (its
#: network is read for them); past it the network is not read at all
NEIGHBOURS_LISTED_UP_TO = 10_000


def _keys_configured() -> bool:
    return bool(get_settings().api_keys())


def _tenant_of(request: Request) -> str | None:
    """The caller's tenant when the request tells it (open mode, or a key in a header); None
    when keys are configured and the request carries none (a page shell)."""
    headers = request.headers
    authorization, x_api_key = headers.get("authorization"), headers.get("x-api-key")
    if _keys_configured() and not (authorization or x_api_key):
        return None
    return resolve_tenant(authorization, x_api_key)  # raises 401 on a wrong key


def _html(text: str, status: int = 200) -> HTMLResponse:
    return HTMLResponse(text, status_code=status, headers=NO_STORE)


def _page_tenant(request: Request) -> str | None:
    """The tenant a page request tells (:func:`_tenant_of`); None also for a refused key, whose
    page then asks for a key like a request without one."""
    try:
        return _tenant_of(request)
    except HTTPException:
        return None


def _not_found_page(what: str, auth: bool) -> HTMLResponse:
    return _html(page("Not found", not_found_body(what), kind="missing", auth=auth), 404)


class _Missing(Exception):
    """No such system for the tenant, or no such revision of it: what the 404 page names."""

    def __init__(self, what: str) -> None:
        super().__init__(what)
        self.what = what


def _revision_number(raw: str | None) -> int | None:
    """``?revision=`` as a number (None: the current revision); anything but a positive integer is a
    revision no system has."""
    if raw is None or raw == "":
        return None
    if not (raw.isascii() and raw.isdigit()) or len(raw) > 9 or int(raw) < 1:
        raise _Missing(f"Revision {raw!r} of this system")
    return int(raw)


def _system_page(tenant: str, system_id: str, revision: int | None = None) -> tuple[str, str]:
    """(name, content) of revision ``revision`` (None: the current one) of the tenant's system;
    :class:`_Missing` when it has no such system or revision.

    The content of a revision comes from :data:`SYSTEM_PAGES` when it was rendered before (keyed by
    the system, the revision, the drawing limits and whether a later revision exists, whose removals
    the page marks); its definition, indices and changes are read only when it was not (and the network
    only when it is drawn or has at most :data:`NEIGHBOURS_LISTED_UP_TO` couplings), and the page is
    rendered after the database session has ended (:func:`app.services.dashboard.system_page_data`).
    The revision picker and the assets bound to the system's units (with their health,
    :mod:`app.services.bound_assets`) are put in at every request. Past the drawing limits
    (``UI_DRAWING_MAX_UNITS``, ``UI_DRAWING_MAX_COUPLINGS``) the page has a summary in place of the
    drawing (docs/ui.md)."""
    settings = get_settings()
    limits = (settings.ui_drawing_max_units, settings.ui_drawing_max_couplings)
    try:
        data = dashboard.system_page_data(tenant, system_id, revision, limits=limits,
                                          neighbours_up_to=NEIGHBOURS_LISTED_UP_TO,
                                          listed_up_to=LISTED_REVISIONS, rendered=SYSTEM_PAGES.get)
    except NotFound as missing:
        raise _Missing(missing.detail) from None
    entries = [RevisionEntry(*listed) for listed in data.listed]
    picker = revision_picker(data.system_id, entries, data.number, data.current, data.total)
    if data.cached is not None:
        return data.name, with_assets(with_picker(data.cached, picker), data.bound)
    definition = data.definition or {}
    shown = Shown(revision=data.number, current=data.current, changes=data.changes,
                        next_changes=data.next_changes)
    content = system_content(system_id, data.name, definition.get("description"), definition, data.coupling or {},
                                   data.graph, drawing_limits=limits, n_couplings=data.n_couplings, shown=shown)
    SYSTEM_PAGES.put(data.key, content)
    return data.name, with_assets(with_picker(content, picker), data.bound)


def _asset_duty(tenant: str, asset_id: str) -> str | None:
    """The asset's duty panels, lives and outlooks (:func:`duty_panels`), or None when the tenant
    has no such asset (:func:`app.services.dashboard.asset_duty_data`)."""
    data = dashboard.asset_duty_data(tenant, asset_id, LISTED_LOAD_RECORDS)
    if data is None:
        return None
    lives = {cid: ComponentLives(**life) for cid, life in data.lives.items()}
    return duty_panels(data.components, data.records, data.totals, lives, data.outlooks)


@router.get("/", response_class=HTMLResponse)
def fleet_page() -> HTMLResponse:
    return _html(page("Fleet", fleet_body(), kind="fleet", auth=_keys_configured()))


@router.get("/systems/{system_id}", response_class=HTMLResponse)
def system_page(system_id: str, request: Request, revision: str | None = None) -> HTMLResponse:
    """A system's page at its current revision, or at ``?revision=n`` (docs/ui.md)."""
    auth, tenant = _keys_configured(), _page_tenant(request)
    if tenant is None:  # keys configured, none presented: the page fetches its content with the key
        query = f"?revision={quote(revision, safe='')}" if revision else ""
        body = loading_body(f"/ui/fragments/systems/{quote(system_id, safe='')}{query}")
        return _html(page("System", body, kind="system", auth=auth))
    try:
        number = _revision_number(revision)
        name, content = _system_page(tenant, system_id, number)
    except _Missing as missing:
        return _not_found_page(missing.what, auth)
    title = name if number is None else f"{name}, revision {number}"
    return _html(page(title, f'<div id="content">{content}</div>', kind="system", auth=auth))


@router.get("/fragments/systems/{system_id}", response_class=HTMLResponse)
def system_fragment(system_id: str, request: Request, revision: str | None = None) -> HTMLResponse:
    """The system page's content alone (at ``?revision=n`` too), for a page that fetched it with its key."""
    tenant = _tenant_of(request)
    if tenant is None:
        tenant = resolve_tenant(None, None)  # 401
    try:
        _, content = _system_page(tenant, system_id, _revision_number(revision))
    except _Missing as missing:
        return _html(not_found_body(missing.what), 404)
    return _html(content)


@router.get("/assets/{asset_id}", response_class=HTMLResponse)
def asset_page(asset_id: str, request: Request) -> HTMLResponse:
    auth, tenant = _keys_configured(), _page_tenant(request)
    if tenant is not None and dashboard.asset_version(tenant, asset_id) is None:
        return _not_found_page("This asset", auth)
    return _html(page("Asset", asset_body(asset_id), kind="asset", auth=auth,
                            attrs={"asset-id": asset_id}))


@router.get("/fragments/assets/{asset_id}/duty", response_class=HTMLResponse)
def asset_duty_fragment(asset_id: str, request: Request) -> HTMLResponse:
    """Each component's duty panel on the asset page: its what-if form and its latest load records, and
    its lives: the life now, a removed unit, its renewals and reconfigurations (docs/ui.md). The page
    fetches it with its key, and again whenever the asset's version changes."""
    tenant = _tenant_of(request)
    if tenant is None:
        tenant = resolve_tenant(None, None)  # 401
    content = _asset_duty(tenant, asset_id)
    if content is None:
        return _html(not_found_body("This asset"), 404)
    return _html(content)


@router.get("/alerts", response_class=HTMLResponse)
def alerts_page() -> HTMLResponse:
    """The alerts page: open alerts, rules, the event feed and webhook deliveries, all read by the page
    from the public API with the caller's key (docs/ui.md), so the shell holds no tenant's data."""
    return _html(page("Alerts", alerts_body(), kind="alerts", auth=_keys_configured()))


@router.get("/fleets/{name}", response_class=HTMLResponse)
def fleet_fit_page(name: str, request: Request) -> HTMLResponse:
    """A fleet's latest fit (docs/ui.md); a 404 page when the caller's tenant has no such fleet."""
    auth, tenant = _keys_configured(), _page_tenant(request)
    if tenant is not None and not dashboard.fleet_known(tenant, name):
        return _not_found_page("This fleet", auth)
    return _html(page(f"Fleet {name}", fleet_fit_body(name), kind="fleet-fit", auth=auth,
                            attrs={"fleet-name": name}))


@router.get("/events")
async def fleet_events(request: Request) -> Response:
    """Server-sent events for the overview: ``assets`` once at the start (``{"count"}``) and whenever the
    tenant's assets change, naming the assets written or created (``changed``) and those deleted
    (``removed``); the page then reads the summary again. Every :data:`POLL_SECONDS` the stream reads
    one aggregate row of the tenant's assets, and their versions only when that row moved."""
    tenant = _tenant_of(request)
    if tenant is None:
        tenant = resolve_tenant(None, None)  # 401
    mark = await run_in_threadpool(dashboard.tenant_mark, tenant)
    versions = await run_in_threadpool(dashboard.tenant_versions, tenant)

    async def stream() -> AsyncIterator[bytes]:
        nonlocal mark, versions
        loop = asyncio.get_running_loop()
        started = last_sent = loop.time()
        yield format_sse_event(event="assets", data_str=json.dumps({"count": len(versions)}), retry=RETRY_MS)
        while loop.time() - started < STREAM_SECONDS:
            await asyncio.sleep(POLL_SECONDS)
            if server_stopping() or await request.is_disconnected():
                return
            now = await run_in_threadpool(dashboard.tenant_mark, tenant)
            if now != mark:
                mark = now
                fresh = await run_in_threadpool(dashboard.tenant_versions, tenant)
                changed = sorted(aid for aid, v in fresh.items() if versions.get(aid) != v)
                removed = sorted(aid for aid in versions if aid not in fresh)
                versions = fresh
                if changed or removed:
                    last_sent = loop.time()
                    data = {"count": len(fresh), "changed": changed, "removed": removed}
                    yield format_sse_event(event="assets", data_str=json.dumps(data))
                    continue
            if loop.time() - last_sent > HEARTBEAT_SECONDS:
                last_sent = loop.time()
                yield format_sse_event(comment="keep-alive")

    return EventSourceResponse(stream(), headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})


@router.get("/assets/{asset_id}/events")
async def asset_events(asset_id: str, request: Request) -> Response:
    """Server-sent events: ``version`` once at the start and whenever the asset's stored
    version changes (any measurement applied, retracted or corrected, by any route or
    worker); ``gone`` when the asset is deleted. The key comes in a header, as for every
    other request: the page reads the stream with ``fetch``, which can send one (an
    ``EventSource`` cannot, and a key in the URL would reach access logs and histories)."""
    tenant = _tenant_of(request)
    if tenant is None:
        tenant = resolve_tenant(None, None)  # 401
    version = await run_in_threadpool(dashboard.asset_version, tenant, asset_id)
    if version is None:
        raise HTTPException(status_code=404, detail=f"asset {asset_id!r} does not exist")

    async def stream() -> AsyncIterator[bytes]:
        loop = asyncio.get_running_loop()
        started = last_sent = loop.time()
        last = version
        yield format_sse_event(event="version", data_str=json.dumps({"version": last}), retry=RETRY_MS)
        while loop.time() - started < STREAM_SECONDS:
            await asyncio.sleep(POLL_SECONDS)
            if server_stopping() or await request.is_disconnected():
                return
            now = await run_in_threadpool(dashboard.asset_version, tenant, asset_id)
            if now is None:
                yield format_sse_event(event="gone", data_str="{}")
                return
            if now != last:
                last = now
                last_sent = loop.time()
                yield format_sse_event(event="version", data_str=json.dumps({"version": now}))
            elif loop.time() - last_sent > HEARTBEAT_SECONDS:
                last_sent = loop.time()
                yield format_sse_event(comment="keep-alive")

    return EventSourceResponse(stream(), headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})


#: how long a browser may keep a static file fetched at its versioned URL (``?v=<package version>``, as
#: every page links them): a new release links new URLs, so the file there never changes
VERSIONED_CACHE = "public, max-age=31536000, immutable"
#: a static file at any other URL (no version, or another release's) is checked again at every use
UNVERSIONED_CACHE = "no-cache"


class VersionedStaticFiles(StaticFiles):
    """The dashboard's static files, each with the ``Cache-Control`` its URL allows (docs/ui.md)."""

    async def get_response(self, path: str, scope: Scope) -> Response:
        response = await super().get_response(path, scope)
        if response.status_code in (200, 304):
            asked = parse_qs(scope.get("query_string", b"").decode("latin-1")).get("v")
            response.headers["Cache-Control"] = VERSIONED_CACHE if asked == [__version__] else UNVERSIONED_CACHE
        return response


def install_ui(app: FastAPI) -> None:
    """Mount the dashboard on ``app``: ``/ui/`` pages, ``/ui/static/`` files and ``/`` → ``/ui/``,
    each ``/ui/`` answer with the dashboard's security headers (:mod:`app.ui.headers`)."""
    app.include_router(router)
    app.mount("/ui/static", VersionedStaticFiles(directory=STATIC_DIR), name="ui-static")
    app.add_middleware(UiSecurityHeadersMiddleware)

    @app.get("/", include_in_schema=False)
    def root() -> RedirectResponse:
        return RedirectResponse("/ui/", status_code=307)
