"""Prometheus metrics, JSON logs and request ids (SPEC §5 operations).

Every request gets an ``X-Request-ID`` (the client's, when it sends a sane
one) that appears in each log line written while serving it, with the pid of
the worker process that wrote it.

With several worker processes (``python -m app.serve --workers N``) each process counts
its own requests. When ``PROMETHEUS_MULTIPROC_DIR`` names a directory (``make
run`` sets one and empties it at start), prometheus-client keeps every
counter and histogram in a memory-mapped file per process there, and
``/metrics`` sums them: whichever worker answers the scrape reports the whole
service. The stored-assets gauge is read from the database at scrape time, so
it is one number however many processes serve.
"""

from __future__ import annotations

import logging
import os
import re
import sys
import time
import urllib.parse
import uuid
from collections.abc import Callable, Iterator

from prometheus_client import CollectorRegistry, Counter, Histogram, generate_latest
from prometheus_client.core import GaugeMetricFamily, Metric
from prometheus_client.multiprocess import MultiProcessCollector
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.log_lines import JsonFormatter, request_id_var

REGISTRY = CollectorRegistry(auto_describe=True)

REQUESTS = Counter("resonance_http_requests_total", "HTTP requests by route, method and status.",
                   ["method", "route", "status"], registry=REGISTRY)
LATENCY = Histogram("resonance_http_request_duration_seconds", "HTTP request latency by route.",
                    ["method", "route"], registry=REGISTRY,
                    buckets=(0.001, 0.0025, 0.005, 0.01, 0.02, 0.04, 0.08, 0.16, 0.32, 0.64, 1.28, 5.0))
MEASUREMENTS_APPLIED = Counter("resonance_measurements_applied_total",
                               "Measurements applied to estimator sessions.", registry=REGISTRY)
MEASUREMENT_DUPLICATES = Counter("resonance_measurement_duplicates_total",
                                 "Measurements recognised as duplicates and not applied again.",
                                 registry=REGISTRY)
MEASUREMENTS_REFUSED = Counter("resonance_measurements_refused_total",
                               "Readings refused by the guards (reason: impossible or outlier).",
                               ["reason"], registry=REGISTRY)
MEASUREMENTS_GUARDED = Counter("resonance_measurements_guarded_total",
                               "Readings applied robustly or forced (treatment: robust or forced).",
                               ["treatment"], registry=REGISTRY)
DEGENERATE_UPDATES = Counter("resonance_degenerate_updates_total",
                             "Updates that left a cloud degenerate, after which it was rejuvenated.",
                             registry=REGISTRY)
DATABASE_UNAVAILABLE = Counter("resonance_database_unavailable_total",
                               "Requests (or streamed lines) answered 503 because the database could not be used.",
                               registry=REGISTRY)
SESSIONS_REBUILT = Counter("resonance_sessions_rebuilt_total",
                           "Stored sessions that could not be read and were rebuilt from their measurements.",
                           registry=REGISTRY)
SESSIONS_REBUILT_ON_OTHER_PLATFORM = Counter(
    "resonance_sessions_rebuilt_on_other_platform_total",
    "Sessions rebuilt from their records because their snapshot was made on another platform.",
    registry=REGISTRY)
SNAPSHOTS_WRITTEN = Counter("resonance_snapshots_written_total",
                            "Session snapshots written outside a change (trigger: records, interval, eviction, "
                            "shutdown or rebuild).", ["trigger"], registry=REGISTRY)
SNAPSHOT_FAILURES = Counter("resonance_snapshot_failures_total",
                            "Session snapshots that could not be written (the records stay the truth; the next "
                            "trigger tries again).", registry=REGISTRY)
RECORDS_REPLAYED = Histogram("resonance_session_records_replayed",
                             "Records replayed after a component's snapshot when its session is loaded.",
                             registry=REGISTRY, buckets=(0, 1, 2, 4, 8, 16, 32, 64, 128, 256, 1024, 4096))
MEASUREMENT_CHANGES = Counter("resonance_measurement_changes_total",
                              "Stored measurements retracted or corrected (action).", ["action"],
                              registry=REGISTRY)
LOAD_RECORDS = Counter("resonance_load_records_total",
                       "Load records stored, changed or removed (SPEC §7).", registry=REGISTRY)
ALERT_EVENTS = Counter("resonance_alert_events_total", "Alert events written (type: raised or cleared).",
                       ["type"], registry=REGISTRY)
WEBHOOK_DELIVERIES = Counter("resonance_webhook_deliveries_total",
                             "Webhook delivery attempts (outcome: delivered, retry or failed).", ["outcome"],
                             registry=REGISTRY)
ESTIMATOR_UPDATE_SECONDS = Histogram(
    "resonance_estimator_update_seconds", "Time of one estimator update (one measurement).",
    registry=REGISTRY,
    buckets=(0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.5),
)


class StoredAssetsCollector:
    """The ``resonance_active_assets`` gauge: assets stored, counted when scraped.

    ``count`` is set by the application (it needs the database); until then,
    and when it fails, the gauge is NaN.
    """

    def __init__(self) -> None:
        self.count: Callable[[], float] = lambda: float("nan")

    def collect(self) -> Iterator[Metric]:
        yield GaugeMetricFamily("resonance_active_assets", "Assets stored.", value=self.count())


ACTIVE_ASSETS = StoredAssetsCollector()
REGISTRY.register(ACTIVE_ASSETS)

#: The environment variable that switches prometheus-client to multi-process mode.
MULTIPROCESS_ENV = "PROMETHEUS_MULTIPROC_DIR"


def metrics_text() -> bytes:
    """The Prometheus exposition of the whole service (all workers in multi-process mode)."""
    if not os.environ.get(MULTIPROCESS_ENV):
        return generate_latest(REGISTRY)
    registry = CollectorRegistry()
    MultiProcessCollector(registry)
    registry.register(ACTIVE_ASSETS)
    return generate_latest(registry)

_REQUEST_ID_RE = re.compile(r"^[A-Za-z0-9._:-]{1,128}$")


def configure_logging(level: str) -> None:
    """Send JSON log lines to stderr at ``level``."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter())
    root = logging.getLogger("app")
    root.handlers = [handler]
    root.setLevel(level)
    root.propagate = False


#: Query parameters whose values never reach a log: keys and tokens of any name.
SECRET_PARAMETER = re.compile(r"^(?:api[-_]?key|x-api-key|[\w.-]*token)$", re.IGNORECASE)
#: Request headers whose values never reach a log (uvicorn's trace level logs whole scopes).
SECRET_HEADERS = frozenset({b"authorization", b"x-api-key", b"cookie", b"proxy-authorization"})
REDACTED = "[redacted]"
_QUERY_PAIR = re.compile(r"(?<=[?&;])([^=&;\s\"#?]+)=([^&;\s\"#]*)")
#: The loggers of the server that write request lines: uvicorn's access log, and its error log,
#: which writes the WebSocket handshakes (``"WebSocket /path?query" [accepted]``) and, at its
#: trace level, whole ASGI scopes.
SERVER_LOGGERS = ("uvicorn.access", "uvicorn.error", "uvicorn.asgi")


def redact_query(text: str) -> str:
    """``text`` with the value of every key or token query parameter replaced by ``[redacted]``.

    A parameter's name is read percent-decoded, as the application reads it, so
    ``?api%5Fkey=`` is redacted as ``?api_key=`` is.
    """
    if "=" not in text:
        return text

    def one(match: re.Match[str]) -> str:
        name = urllib.parse.unquote_plus(match.group(1))
        return f"{match.group(1)}={REDACTED}" if SECRET_PARAMETER.match(name) else match.group(0)

    return _QUERY_PAIR.sub(one, text)


def _redact_value(value: object) -> object:
    if isinstance(value, str):
        return redact_query(value)
    if isinstance(value, dict) and ("headers" in value or "query_string" in value):  # an ASGI scope
        clean = dict(value)
        if isinstance(clean.get("query_string"), bytes):
            clean["query_string"] = redact_query("?" + clean["query_string"].decode("latin-1"))[1:].encode("latin-1")
        if isinstance(clean.get("headers"), (list, tuple)):
            clean["headers"] = [(k, REDACTED.encode() if isinstance(k, bytes) and k.lower() in SECRET_HEADERS else v)
                                for k, v in clean["headers"]]
        return clean
    return value


class RedactSecretsFilter(logging.Filter):
    """Rewrites a log record so no API key or token in a URL (or a logged scope) is written."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str):
            record.msg = redact_query(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(_redact_value(arg) for arg in record.args)
        elif isinstance(record.args, dict):
            record.args = {k: _redact_value(v) for k, v in record.args.items()}
        return True


def install_log_redaction() -> None:
    """Put a :class:`RedactSecretsFilter` on each of the server's loggers (once), in this process.

    Installed when the application is built, so it holds under any server that runs it
    (``python -m app.serve``, ``uvicorn app.main:app``); uvicorn configures its loggers
    before it imports the application, so the filter stays.
    """
    for name in SERVER_LOGGERS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, RedactSecretsFilter) for f in logger.filters):
            logger.addFilter(RedactSecretsFilter())


def route_template(scope: Scope) -> str:
    route = scope.get("route")
    path = getattr(route, "path", None)
    return path if isinstance(path, str) else "unmatched"


class RequestContextMiddleware:
    """Assigns a request id, counts requests and observes their latency by route."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        self.log = logging.getLogger("app.access")

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        given = headers.get(b"x-request-id", b"").decode("latin-1")
        rid = given if _REQUEST_ID_RE.match(given) else uuid.uuid4().hex
        token = request_id_var.set(rid)
        start = time.perf_counter()
        status_holder = {"status": 500}

        async def send_wrapper(message: Message) -> None:
            kind = message["type"]
            if kind in ("http.response.start", "websocket.http.response.start"):
                status_holder["status"] = message["status"]
                message.setdefault("headers", [])
                message["headers"] = [*message["headers"], (b"x-request-id", rid.encode())]
            elif kind == "websocket.accept":
                status_holder["status"] = 101  # the handshake's answer: switching protocols
            elif kind == "websocket.close" and status_holder["status"] == 500:
                status_holder["status"] = 403  # closed before it was accepted: refused
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            elapsed = time.perf_counter() - start
            route = route_template(scope)
            method = scope.get("method", "WS")
            REQUESTS.labels(method, route, str(status_holder["status"])).inc()
            LATENCY.labels(method, route).observe(elapsed)
            self.log.info("request", extra={"method": method, "path": scope.get("path"),
                                            "status": status_holder["status"],
                                            "duration_ms": round(elapsed * 1000, 3)})
            request_id_var.reset(token)
