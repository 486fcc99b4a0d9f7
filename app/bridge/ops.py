"""What an operator sees of a running bridge: Prometheus metrics, a health and a readiness
endpoint on a small HTTP server of its own, and JSON log lines like the service's."""

from __future__ import annotations

import json
import logging
import sys
import threading
from collections.abc import Callable
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, Counter, Gauge, Histogram, generate_latest

from app.log_lines import JsonFormatter

log = logging.getLogger("app.bridge")


class BridgeMetrics:
    """The bridge's metrics, in a registry of their own."""

    def __init__(self) -> None:
        r = self.registry = CollectorRegistry(auto_describe=True)
        self.received = Counter("resonance_bridge_received_total",
                                "Messages received from the broker, per source whose filter they match "
                                "(source \"\": none).", ["source"], registry=r)
        self.applied = Counter("resonance_bridge_applied_total", "Readings the service stored and applied.",
                               ["source"], registry=r)
        self.duplicates = Counter("resonance_bridge_duplicates_total",
                                  "Readings the service already held, or the queue did (a message delivered "
                                  "again), not applied again.",
                                  ["source"], registry=r)
        self.refused = Counter("resonance_bridge_refused_total",
                               "Readings the service refused (status: 422, 409, 404), sent to the dead-letter topic.",
                               ["source", "status"], registry=r)
        self.malformed = Counter("resonance_bridge_malformed_total",
                                 "Messages that gave no reading (not JSON, a field missing or not a finite "
                                 "number, a topic no source reads), sent to the dead-letter topic.",
                                 ["source"], registry=r)
        self.dead_letters = Counter("resonance_bridge_dead_letters_total", "Dead letters published (reason).",
                                    ["reason"], registry=r)
        self.reconnects = Counter("resonance_bridge_reconnects_total",
                                  "Connections to the broker made again after one was lost.", registry=r)
        self.service_retries = Counter("resonance_bridge_service_retries_total",
                                       "Posts to the service that found it unavailable and are tried again.",
                                       registry=r)
        self.queued = Gauge("resonance_bridge_queued", "Readings in the local queue, not yet stored by the service.",
                            registry=r)
        self.held = Gauge("resonance_bridge_held",
                          "Messages received and not acknowledged because the local queue is full "
                          "(the broker keeps them).", registry=r)
        self.lag = Gauge("resonance_bridge_lag_seconds",
                         "How long the oldest reading not yet stored by the service has waited.", registry=r)
        self.connected = Gauge("resonance_bridge_broker_connected", "1 while connected to the broker.", registry=r)
        self.service_up = Gauge("resonance_bridge_service_up",
                                "1 while the service answers the bridge's posts, 0 while it is unavailable.",
                                registry=r)
        self.published = Counter("resonance_bridge_published_total",
                                 "Results published and acknowledged by the broker (kind: rul, event).",
                                 ["kind"], registry=r)
        self.publish_retries = Counter("resonance_bridge_publish_retries_total",
                                       "Results the broker did not take in time (or could not be sent to), "
                                       "published again later (kind: rul, event).", ["kind"], registry=r)
        self.rul_due = Gauge("resonance_bridge_rul_due",
                             "Components whose RUL summary waits to be published.", registry=r)
        self.events_position = Gauge("resonance_bridge_events_position",
                                     "The alert event feed's position the bridge has published up to.",
                                     registry=r)
        self.sparkplug_stale = Gauge("resonance_bridge_sparkplug_stale",
                                     "1 while a Sparkplug B source's device is stale (after its NDEATH or DDEATH, "
                                     "until its next birth).", ["source"], registry=r)
        self.sparkplug_rebirths = Counter("resonance_bridge_sparkplug_rebirth_requests_total",
                                          "Rebirths asked of Sparkplug B edge nodes (NCMD Node Control/Rebirth), "
                                          "by reason: alias, seq, stale, unborn, awaiting_rebirth.",
                                          ["reason"], registry=r)
        self.sparkplug_not_applied = Counter("resonance_bridge_sparkplug_not_applied_total",
                                             "Sparkplug B DATA messages whose readings were not applied, by reason: "
                                             "stale, unborn, unknown_alias, awaiting_rebirth (dead-lettered).",
                                             ["source", "reason"], registry=r)
        self.opcua_connected = Gauge("resonance_bridge_opcua_subscribed",
                                     "1 while the bridge is subscribed to the OPC UA server's nodes.", registry=r)
        self.delivery = Histogram("resonance_bridge_delivery_seconds",
                                  "From a message's receipt to its reading stored by the service.", registry=r,
                                  buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 300))

    def text(self) -> bytes:
        return generate_latest(self.registry)


#: what /healthz and /readyz say: (ready, the JSON body)
StatusProbe = Callable[[], tuple[bool, bool, dict[str, Any]]]


class OpsServer:
    """``GET /metrics``, ``/healthz`` (200 while the bridge's threads run) and ``/readyz`` (200 while it is
    connected to the broker and the service answers) on ``host:port``, in a daemon thread."""

    def __init__(self, host: str, port: int, metrics: BridgeMetrics, probe: StatusProbe) -> None:
        ops = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 - the http.server name
                path = self.path.split("?", 1)[0]
                if path == "/metrics":
                    ops._send(self, 200, metrics.text(), CONTENT_TYPE_LATEST)
                elif path in ("/healthz", "/readyz"):
                    alive, ready, body = probe()
                    ok = alive if path == "/healthz" else alive and ready
                    ops._send(self, 200 if ok else 503, json.dumps(body).encode(), "application/json")
                else:
                    ops._send(self, 404, b'{"detail": "not found: /metrics, /healthz and /readyz are served"}',
                              "application/json")

            def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the http.server name
                log.debug("ops request: " + format, *args)

        self.server = ThreadingHTTPServer((host, port), Handler)
        self.server.daemon_threads = True
        self.thread = threading.Thread(target=self.server.serve_forever, name="bridge-ops", daemon=True)

    @property
    def port(self) -> int:
        return int(self.server.server_address[1])

    @staticmethod
    def _send(handler: BaseHTTPRequestHandler, status: int, body: bytes, media: str) -> None:
        handler.send_response(status)
        handler.send_header("Content-Type", media)
        handler.send_header("Content-Length", str(len(body)))
        handler.end_headers()
        handler.wfile.write(body)

    def start(self) -> None:
        self.thread.start()

    def stop(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def configure_logging(level: str) -> None:
    """JSON log lines on stderr (the service's format, :mod:`app.log_lines`) at ``level``."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter())
    root = logging.getLogger("app")
    root.handlers = [handler]
    root.setLevel(level.upper())
    root.propagate = False
    # the clients' own messages, as JSON lines too (asyncua warns of every revised setting: errors only)
    for name, least in (("paho", logging.WARNING), ("asyncua", logging.ERROR)):
        library = logging.getLogger(name)
        library.handlers = [handler]
        library.setLevel(least)
        library.propagate = False
