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
from dataclasses import asdict
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, quote

from fastapi import APIRouter, FastAPI, HTTPException, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import EventSourceResponse, HTMLResponse, RedirectResponse, Response
from fastapi.sse import format_sse_event
from fastapi.staticfiles import StaticFiles
from sqlalchemy import func, select
from sqlalchemy.orm import defer, selectinload
from starlette.types import Scope

from app import __version__
from app.api.deps import resolve_tenant
from app.api.stopping import server_stopping
from app.config import get_settings
from app.db.models import Asset, LifeRecord, LoadRecord, System, SystemRevision
from app.db.session import get_sessionmaker
from app.services import bound_assets, fleets, tracker_store
from app.services import life_records as life_records_service
from app.services import outlook as outlook_service
from app.services.locks import ASSET_LOCKS
from app.ui import pages
from app.ui.headers import UiSecurityHeadersMiddleware
from app.ui.page_cache import PageCache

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
    return _html(pages.page("Not found", pages.not_found_body(what), kind="missing", auth=auth), 404)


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


def _picker_entries(session: Any, row: System, shown: int) -> tuple[list[pages.RevisionEntry], int]:
    """The revisions the picker lists (the latest :data:`pages.LISTED_REVISIONS`, and the shown one),
    newest first, and how many the system has; only their numbers, dates and summaries are read."""
    columns = (SystemRevision.revision, SystemRevision.created_at, SystemRevision.changes["summary"].as_string())
    where = SystemRevision.system_id == row.id
    found = session.execute(select(*columns).where(where).order_by(SystemRevision.revision.desc())
                            .limit(pages.LISTED_REVISIONS)).all()
    if found and shown < found[-1][0]:
        found += session.execute(select(*columns).where(where, SystemRevision.revision == shown)).all()
    total = int(session.scalar(select(func.count()).select_from(SystemRevision).where(where)) or 0)
    entries = [pages.RevisionEntry(int(r), at, summary) for r, at, summary in found]
    if not any(e.revision == row.revision for e in entries):  # a system stored before its revisions were
        entries.insert(0, pages.RevisionEntry(row.revision, row.created_at, None))
        total += 1
    return entries, total


def _system_page(tenant: str, system_id: str, revision: int | None = None) -> tuple[str, str]:
    """(name, content) of revision ``revision`` (None: the current one) of the tenant's system;
    :class:`_Missing` when it has no such system or revision.

    The content of a revision comes from :data:`SYSTEM_PAGES` when it was rendered before (keyed by
    the system, the revision, the drawing limits and whether a later revision exists, whose removals
    the page marks); its definition, indices and changes are read only when it was not (and the network
    only when it is drawn or has at most :data:`NEIGHBOURS_LISTED_UP_TO` couplings), and the page is
    rendered after the database session has ended. The revision picker and the assets bound to the
    system's units (with their health, :mod:`app.services.bound_assets`) are put in at every request.
    Past the drawing limits (``UI_DRAWING_MAX_UNITS``, ``UI_DRAWING_MAX_COUPLINGS``) the page has a
    summary in place of the drawing (docs/ui.md)."""
    settings = get_settings()
    limits = (settings.ui_drawing_max_units, settings.ui_drawing_max_couplings)
    heavy = [defer(System.definition), defer(System.coupling), defer(System.graph)]
    with get_sessionmaker()() as session:
        row = session.get(System, system_id, options=heavy)
        if row is None or row.tenant != tenant:
            raise _Missing("This system")
        current = row.revision
        number = current if revision is None else revision
        if number > current:
            raise _Missing(f"Revision {number} of this system")
        rev_options = [defer(SystemRevision.definition), defer(SystemRevision.coupling),
                       defer(SystemRevision.graph), defer(SystemRevision.changes)]
        stored = session.get(SystemRevision, (row.id, number), options=rev_options)
        if stored is None and number != current:
            raise _Missing(f"Revision {number} of this system")
        entries, total = _picker_entries(session, row, number)
        picker = pages.revision_picker(row.id, entries, number, current, total)
        key = (row.id, number, limits, number < current)
        cached = SYSTEM_PAGES.get(key)
        source: System | SystemRevision = row if number == current or stored is None else stored
        name = row.name if source is row else str(session.scalar(
            select(SystemRevision.definition["name"].as_string()).where(
                SystemRevision.system_id == row.id, SystemRevision.revision == number)))
        bound = [asdict(b) for b in bound_assets.bound_components(session, tenant, row.id)]
        if cached is not None:
            return name, pages.with_assets(pages.with_picker(cached, picker), bound)
        drawn = source.n_units <= limits[0] and source.n_couplings <= limits[1]
        graph = source.graph if drawn or source.n_couplings <= NEIGHBOURS_LISTED_UP_TO else None
        definition, coupling, n_couplings = source.definition, source.coupling, source.n_couplings
        changes = stored.changes if stored is not None else None
        following = (session.scalar(select(SystemRevision.changes).where(
            SystemRevision.system_id == row.id, SystemRevision.revision == number + 1))
            if number < current else None)
    shown = pages.Shown(revision=number, current=current, changes=changes, next_changes=following)
    content = pages.system_content(system_id, name, definition.get("description"), definition, coupling, graph,
                                   drawing_limits=limits, n_couplings=n_couplings, shown=shown)
    SYSTEM_PAGES.put(key, content)
    return name, pages.with_assets(pages.with_picker(content, picker), bound)


def _asset_version(tenant: str, asset_id: str) -> int | None:
    with get_sessionmaker()() as session:
        return session.scalar(select(Asset.version).where(Asset.id == asset_id, Asset.tenant == tenant))


def _asset_duty(tenant: str, asset_id: str) -> str | None:
    """The asset's duty panels, lives and outlooks (:func:`pages.duty_panels`), or None when the tenant
    has no such asset: each component's configuration, its count of load records, its latest
    :data:`pages.LISTED_LOAD_RECORDS` records, its life records and its future
    (:func:`app.services.outlook.outlook`, from its tracker at the asset's stored version), read in one
    session and rendered after it."""
    with get_sessionmaker()() as session:
        asset = session.get(Asset, asset_id, options=[selectinload(Asset.components)])
        if asset is None or asset.tenant != tenant:
            return None
        with ASSET_LOCKS.hold(asset_id):
            _, trackers, _ = tracker_store.load(session.connection(), tenant, asset_id)
            outlooks = {cid: outlook_service.outlook(est) for cid, est in trackers.items()}
        components = [(c.id, dict(c.model or {})) for c in asset.components]
        life_records: dict[str, list[dict[str, Any]]] = {}
        for r in session.scalars(select(LifeRecord).where(LifeRecord.asset_id == asset_id).order_by(LifeRecord.id)):
            life_records.setdefault(r.component_id, []).append(life_records_service.public(r))
        lives = {c.id: pages.ComponentLives(unit_id=c.unit_id, n_particles=int(c.n_particles),
                                            disturbance_scale=float(c.disturbance_scale),
                                            unit_removed=bool(c.unit_removed),
                                            initial=dict(c.initial) if c.initial else None,
                                            records=life_records.get(c.id, []))
                 for c in asset.components}
        totals = {cid: int(n) for cid, n in session.execute(
            select(LoadRecord.component_id, func.count()).where(LoadRecord.asset_id == asset_id)
            .group_by(LoadRecord.component_id)).all()}
        records: dict[str, list[dict[str, Any]]] = {}
        for cid, _ in components:
            if not totals.get(cid):
                continue
            rows = session.scalars(
                select(LoadRecord).where(LoadRecord.asset_id == asset_id, LoadRecord.component_id == cid)
                .order_by(LoadRecord.cycles.desc()).limit(pages.LISTED_LOAD_RECORDS)).all()
            records[cid] = [{"record_id": r.id, "id": r.client_id, "cycles": r.cycles, "kind": r.kind,
                             "value": r.value, "stress_ratio": r.stress_ratio, "received_at": r.received_at}
                            for r in reversed(rows)]
    return pages.duty_panels(components, records, totals, lives, outlooks)


def _tenant_mark(tenant: str) -> tuple[Any, ...]:
    """What changes whenever one of the tenant's assets is written, created or deleted: one aggregate row
    (versions only grow; a deletion lowers the count, a creation raises the latest creation time)."""
    with get_sessionmaker()() as session:
        row = session.execute(select(func.count(), func.coalesce(func.sum(Asset.version), 0),
                                     func.max(Asset.created_at)).where(Asset.tenant == tenant)).one()
    return tuple(row)


def _tenant_versions(tenant: str) -> dict[str, int]:
    with get_sessionmaker()() as session:
        rows = session.execute(select(Asset.id, Asset.version).where(Asset.tenant == tenant))
        return {aid: int(v) for aid, v in rows}


def _fleet_known(tenant: str, name: str) -> bool:
    with get_sessionmaker()() as session:
        return fleets.fleet_known(session, tenant, name)




@router.get("/", response_class=HTMLResponse)
def fleet_page() -> HTMLResponse:
    return _html(pages.page("Fleet", pages.fleet_body(), kind="fleet", auth=_keys_configured()))


@router.get("/systems/{system_id}", response_class=HTMLResponse)
def system_page(system_id: str, request: Request, revision: str | None = None) -> HTMLResponse:
    """A system's page at its current revision, or at ``?revision=n`` (docs/ui.md)."""
    auth, tenant = _keys_configured(), _page_tenant(request)
    if tenant is None:  # keys configured, none presented: the page fetches its content with the key
        query = f"?revision={quote(revision, safe='')}" if revision else ""
        body = pages.loading_body(f"/ui/fragments/systems/{quote(system_id, safe='')}{query}")
        return _html(pages.page("System", body, kind="system", auth=auth))
    try:
        number = _revision_number(revision)
        name, content = _system_page(tenant, system_id, number)
    except _Missing as missing:
        return _not_found_page(missing.what, auth)
    title = name if number is None else f"{name}, revision {number}"
    return _html(pages.page(title, f'<div id="content">{content}</div>', kind="system", auth=auth))


@router.get("/fragments/systems/{system_id}", response_class=HTMLResponse)
def system_fragment(system_id: str, request: Request, revision: str | None = None) -> HTMLResponse:
    """The system page's content alone (at ``?revision=n`` too), for a page that fetched it with its key."""
    tenant = _tenant_of(request)
    if tenant is None:
        tenant = resolve_tenant(None, None)  # 401
    try:
        _, content = _system_page(tenant, system_id, _revision_number(revision))
    except _Missing as missing:
        return _html(pages.not_found_body(missing.what), 404)
    return _html(content)


@router.get("/assets/{asset_id}", response_class=HTMLResponse)
def asset_page(asset_id: str, request: Request) -> HTMLResponse:
    auth, tenant = _keys_configured(), _page_tenant(request)
    if tenant is not None and _asset_version(tenant, asset_id) is None:
        return _not_found_page("This asset", auth)
    return _html(pages.page("Asset", pages.asset_body(asset_id), kind="asset", auth=auth,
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
        return _html(pages.not_found_body("This asset"), 404)
    return _html(content)


@router.get("/alerts", response_class=HTMLResponse)
def alerts_page() -> HTMLResponse:
    """The alerts page: open alerts, rules, the event feed and webhook deliveries, all read by the page
    from the public API with the caller's key (docs/ui.md), so the shell holds no tenant's data."""
    return _html(pages.page("Alerts", pages.alerts_body(), kind="alerts", auth=_keys_configured()))


@router.get("/fleets/{name}", response_class=HTMLResponse)
def fleet_fit_page(name: str, request: Request) -> HTMLResponse:
    """A fleet's latest fit (docs/ui.md); a 404 page when the caller's tenant has no such fleet."""
    auth, tenant = _keys_configured(), _page_tenant(request)
    if tenant is not None and not _fleet_known(tenant, name):
        return _not_found_page("This fleet", auth)
    return _html(pages.page(f"Fleet {name}", pages.fleet_fit_body(name), kind="fleet-fit", auth=auth,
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
    mark = await run_in_threadpool(_tenant_mark, tenant)
    versions = await run_in_threadpool(_tenant_versions, tenant)

    async def stream() -> AsyncIterator[bytes]:
        nonlocal mark, versions
        loop = asyncio.get_running_loop()
        started = last_sent = loop.time()
        yield format_sse_event(event="assets", data_str=json.dumps({"count": len(versions)}), retry=RETRY_MS)
        while loop.time() - started < STREAM_SECONDS:
            await asyncio.sleep(POLL_SECONDS)
            if server_stopping() or await request.is_disconnected():
                return
            now = await run_in_threadpool(_tenant_mark, tenant)
            if now != mark:
                mark = now
                fresh = await run_in_threadpool(_tenant_versions, tenant)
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
    version = await run_in_threadpool(_asset_version, tenant, asset_id)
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
            now = await run_in_threadpool(_asset_version, tenant, asset_id)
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
