"""The Resonance ASGI application."""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from sqlalchemy.exc import SQLAlchemyError
from starlette.middleware.gzip import DEFAULT_EXCLUDED_CONTENT_TYPES, GZipMiddleware

from app import __version__
from app.api.body_limit import BodySizeLimitMiddleware
from app.api.docs_pages import install_docs
from app.api.openapi_extras import install_openapi_extras
from app.api.problems import install_problem_handlers
from app.api.routes import (
    alerts,
    asset_summary,
    assets,
    components,
    fleets,
    forecasts,
    health,
    life_records,
    loads,
    measurements,
    system_revisions,
    systems,
    systems_xfmv,
    webhooks,
)
from app.api.stopping import StopCancellationMiddleware
from app.config import get_settings
from app.db.session import get_sessionmaker
from app.observability import ACTIVE_ASSETS, RequestContextMiddleware, configure_logging, install_log_redaction
from app.services import snapshots
from app.services.asset_figures import STORER as FIGURES_STORER
from app.services.assets import count_assets
from app.services.webhooks import start_delivery
from app.ui.routes import install_ui

DESCRIPTION = """Coupling-aware prognostics: FRAM coupling analysis of a system's functions,
particle-filter tracking of fatigue-crack growth per asset, and remaining-useful-life answers.
Errors are RFC 9457 `application/problem+json` documents."""

log = logging.getLogger("app")


def stored_asset_count() -> float:
    """Assets stored, for the ``resonance_active_assets`` gauge (NaN when the database is down)."""
    try:
        with get_sessionmaker()() as session:
            return float(count_assets(session))
    except SQLAlchemyError:
        return float("nan")


@asynccontextmanager
async def lifespan(_: FastAPI) -> AsyncIterator[None]:
    settings = get_settings()
    configure_logging(settings.log_level)
    if not settings.api_keys():
        log.warning('PHM_API_KEYS is not set: the service runs open, every caller is tenant "default"')
    ACTIVE_ASSETS.count = stored_asset_count
    delivery = start_delivery(get_sessionmaker())
    if snapshots.log_mode():
        snapshots.SNAPSHOTTER.start()
    try:
        yield
    finally:
        if delivery is not None:
            delivery.stop()
        # what the cached sessions hold beyond their stored snapshots, so the next start replays little
        snapshots.SNAPSHOTTER.shutdown()
        # the overview's figures being stored, so the next start reads rather than computes them
        FIGURES_STORER.wait(10.0)


def create_app() -> FastAPI:
    """Build the application with its routers, problem handlers and middleware."""
    settings = get_settings()
    install_log_redaction()  # no key or token in a URL reaches the server's access and error logs
    app = FastAPI(title="Resonance", version=__version__, description=DESCRIPTION, lifespan=lifespan,
                  docs_url=None, redoc_url=None)  # served by install_docs, on local assets
    install_problem_handlers(app)
    app.include_router(health.router)
    app.include_router(systems.router)
    app.include_router(system_revisions.router)
    app.include_router(systems_xfmv.router)
    app.include_router(asset_summary.router)  # before /v1/assets/{asset_id}, which would take "summary"
    app.include_router(assets.router)
    app.include_router(measurements.router)
    app.include_router(loads.router)
    app.include_router(life_records.router)
    app.include_router(components.router)
    app.include_router(forecasts.router)
    app.include_router(fleets.router)
    app.include_router(alerts.router)
    app.include_router(alerts.events_router)
    app.include_router(webhooks.router)
    app.webhooks.include_router(webhooks.payloads)
    measurements.install_json_batch_route(app)
    install_ui(app)
    install_docs(app)
    install_openapi_extras(app)
    # large answers (history, measurements, system graphs) compressed for clients that accept gzip;
    # streamed NDJSON is left alone, so each line still reaches the client as it is applied
    app.add_middleware(GZipMiddleware, minimum_size=settings.gzip_minimum_bytes, compresslevel=6,
                       exclude_content_types=(*DEFAULT_EXCLUDED_CONTENT_TYPES, "application/x-ndjson"))
    app.add_middleware(BodySizeLimitMiddleware, max_bytes=settings.max_body_bytes)
    app.add_middleware(StopCancellationMiddleware, retry_after_s=settings.outage_retry_after_s)
    app.add_middleware(RequestContextMiddleware)
    return app


app = create_app()
