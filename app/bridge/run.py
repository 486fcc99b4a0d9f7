"""``resonance bridge MAPPING.toml``: the long-running process that wires the broker, the local
queue and the service together (docs/bridge.md).

Start-up: read and check the mapping (exit 2 with every problem and its line), open the queue,
serve /metrics and the health endpoints, check the mapping's assets against the service (waiting
for a service that is not up yet; exit 2 for an unknown asset or component, 3 for a refused key),
then drain what the queue still holds and subscribe. SIGTERM or SIGINT stops it: the broker
keeps every message not acknowledged, the queue keeps every reading not stored.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

from app.bridge.arguments import add_arguments
from app.bridge.intake import DeadLetters, Intake
from app.bridge.mapping import Mapping, MappingError, check_against_service, describe, load_mapping
from app.bridge.mqtt import MqttLink, SubscriptionStore, jittered
from app.bridge.ops import BridgeMetrics, OpsServer, configure_logging
from app.bridge.poster import Poster
from app.bridge.queue import ReadingQueue
from app.bridge.results import ResultsPublisher
from app.client import NO_RETRIES, ResonanceClient, ResonanceConnectionError, ResonanceError, UnexpectedAnswer

if TYPE_CHECKING:
    from app.bridge.opcua import OpcUaLink
    from app.bridge.opcua_server import ResultsServer
    from app.bridge.sparkplug import SparkplugReader

log = logging.getLogger("app.bridge")

EXIT_OK, EXIT_MAPPING, EXIT_REFUSED, EXIT_UNAVAILABLE = 0, 2, 3, 4


def check_service(mapping: Mapping, client: ResonanceClient, *, wait: bool,
                  stopping: threading.Event | None = None) -> int:
    """Check the mapping's assets against the service (problems on standard error); with ``wait``,
    until the service can be reached (or ``stopping`` is set). An exit status."""
    stopping = stopping or threading.Event()
    delay = 0.5
    while True:
        try:
            problems = check_against_service(mapping, client)
        except ResonanceConnectionError as exc:
            if not wait:
                print(f"resonance bridge: {exc}", file=sys.stderr)
                return EXIT_UNAVAILABLE
            pause = jittered(delay)
            log.warning("waiting for the service to check the mapping's assets (%s); next attempt in %.1f s",
                        exc, pause)
            delay = min(delay * 2, 30.0)
            if stopping.wait(pause):
                return EXIT_OK
            continue
        except ResonanceError as exc:
            if exc.status >= 500 and wait:
                pause = jittered(delay)
                log.warning("the service cannot check the mapping's assets yet (HTTP %s); next attempt in %.1f s",
                            exc.status, pause)
                delay = min(delay * 2, 30.0)
                if stopping.wait(pause):
                    return EXIT_OK
                continue
            print(f"resonance bridge: the service refused the check of the mapping's assets:\n{exc.describe()}",
                  file=sys.stderr)
            if exc.status == 401:
                print("hint: set the service's key in the mapping ([service] key, key_env or key_file)",
                      file=sys.stderr)
            return EXIT_REFUSED if exc.status < 500 else EXIT_UNAVAILABLE
        except UnexpectedAnswer as exc:
            print(f"resonance bridge: the service at {mapping.service_url} answered with an unexpected body: {exc}",
                  file=sys.stderr)
            return EXIT_UNAVAILABLE
        if problems:
            print(describe(problems), file=sys.stderr)
            return EXIT_MAPPING
        return EXIT_OK


class Bridge:
    """One bridge: its mapping, queue, metrics, the broker link, the intake and the poster."""

    def __init__(self, mapping: Mapping) -> None:
        self.mapping = mapping
        self.metrics = BridgeMetrics()
        self.queue = ReadingQueue(Path(mapping.queue.path), mapping.queue.limit, mapping.queue.synchronous)
        self.metrics.queued.set_function(lambda: self.queue.count)
        self.metrics.lag.set_function(self.queue.oldest_age_s)
        self.client = ResonanceClient(mapping.service_url, mapping.service_key, retry=NO_RETRIES,
                                      timeout=mapping.service.timeout_s)
        self._stopping = threading.Event()
        store_conn = self.queue.connect()
        store_lock = threading.Lock()

        def read() -> set[str]:
            with store_lock:
                return self.queue.subscriptions(store_conn)

        def write(filters: Any) -> None:
            with store_lock:
                self.queue.set_subscriptions(store_conn, filters)

        self.link = MqttLink(mapping.broker, mapping.filters, self._offer, self.metrics, SubscriptionStore(read, write))
        self.dead_letters = DeadLetters(mapping.dead_letter.topic, self.link.publish, self.metrics)
        self.sparkplug: SparkplugReader | None = None
        if mapping.sparkplug_sources:
            from app.bridge.sparkplug import SparkplugReader  # protobuf, needed by Sparkplug B sources only

            conn = self.queue.connect()
            try:
                self.sparkplug = SparkplugReader(mapping, self._publish_command, self.metrics, conn)
            finally:
                conn.close()
        self.intake = Intake(mapping, self.queue, self.link.ack, self.dead_letters, self.metrics, self.sparkplug)
        self.opcua: OpcUaLink | None = None
        if mapping.opcua is not None and mapping.opcua_sources:
            from app.bridge.opcua import OpcUaLink  # asyncua, needed by OPC UA sources only

            self.opcua = OpcUaLink(mapping.opcua, mapping.opcua_sources, self.queue, self.dead_letters, self.metrics)
        self.results: ResultsPublisher | None = None
        self.results_client: ResonanceClient | None = None
        self.results_server: ResultsServer | None = None
        if mapping.publish is not None:
            # a client of its own: the poster's is busy with the readings, and must stay so
            self.results_client = ResonanceClient(mapping.service_url, mapping.service_key, retry=NO_RETRIES,
                                                  timeout=mapping.service.timeout_s)
            if mapping.publish.opcua is not None:
                from app.bridge.opcua_server import ResultsServer  # asyncua, needed by [publish.opcua] only

                self.results_server = ResultsServer(mapping.publish.opcua, mapping.publish.components)
            self.results = ResultsPublisher(mapping.publish, self.queue, self.results_client, self.link,
                                            self.metrics, mapping.service.retry_max_s, mapping.service_url,
                                            sink=self.results_server)
        rul_due = self.results.notify if self.results is not None and mapping.publish is not None \
            and (mapping.publish.rul is not None or mapping.publish.opcua is not None) else None
        self.poster = Poster(self.queue, self.client, mapping.service.batch, mapping.service.retry_max_s,
                             self.dead_letters, self.metrics, rul_due, linger_s=mapping.service.linger_ms / 1000.0)
        self.ops: OpsServer | None = None
        if mapping.listen is not None:
            self.ops = OpsServer(*mapping.listen, self.metrics, self.status)

    def _offer(self, message: Any) -> None:
        self.intake.offer(message)

    def _publish_command(self, topic: str, payload: bytes, qos: int) -> None:
        """A Sparkplug B command (a rebirth request): QoS 0 and not retained, as the specification says."""
        self.link.publish(topic, payload, qos=qos, retain=False)

    def status(self) -> tuple[bool, bool, dict[str, Any]]:
        """(alive, ready, the body of /healthz and /readyz)."""
        alive = self.intake.alive and self.poster.alive and self.link.alive
        alive = alive and (self.results is None or self.results.alive)
        alive = alive and (self.opcua is None or self.opcua.alive)
        alive = alive and (self.results_server is None or self.results_server.alive)
        connected, subscribed = self.link.connected, self.link.subscribed
        service = {True: "up", False: "down", None: "unknown"}[self.poster.service_up]
        ready = subscribed and self.poster.service_up is not False and (self.opcua is None or self.opcua.subscribed)
        broker = "subscribed" if subscribed else "connected" if connected else "disconnected"
        body: dict[str, Any] = {"status": "ok" if alive and ready else "degraded" if alive else "failed",
                                "broker": broker, "service": service,
                                "queued": self.queue.count, "limit": self.queue.limit,
                                "lag_s": round(self.queue.oldest_age_s(), 3)}
        if self.results is not None:
            body["publish"] = {"rul_due": self.results.due_now, "events_after": self.results.events_after}
        if self.sparkplug is not None:
            body["sparkplug"] = self.sparkplug.health()
        if self.results_server is not None:
            body["opcua_server"] = {"endpoint": self.results_server.settings.endpoint,
                                    "state": "serving" if self.results_server.ready else "failed"
                                    if not self.results_server.alive else "starting"}
        if self.opcua is not None and self.mapping.opcua is not None:
            body["opcua"] = {"server": self.mapping.opcua.url,
                             "state": "subscribed" if self.opcua.subscribed else "disconnected"}
        return alive, ready, body

    def run(self) -> int:
        if self.ops is not None:
            self.ops.start()
            host = self.mapping.listen[0] if self.mapping.listen else ""
            log.info("serving /metrics, /healthz and /readyz on %s:%s", host, self.ops.port,
                     extra={"fields": {"port": self.ops.port}})
        status = check_service(self.mapping, self.client, wait=True, stopping=self._stopping)
        if status != EXIT_OK or self._stopping.is_set():
            self._close()
            return status
        log.info("the mapping's %d sources are checked; %d readings wait in the queue", len(self.mapping.sources),
                 self.queue.count, extra={"fields": {"filters": list(self.mapping.filters)}})
        if self.results_server is not None:
            self.results_server.start()
        self.poster.start()
        self.intake.start()
        self.link.start()
        if self.results is not None:
            self.results.start()
        if self.opcua is not None:
            self.opcua.start()
        while not self._stopping.wait(1.0):
            pass
        log.info("stopping: the broker keeps what is not acknowledged, the queue what is not stored")
        if self.results is not None:
            self.results.stop()
        if self.opcua is not None:
            self.opcua.stop()
        self.link.stop()
        self.intake.stop()
        self.poster.stop()
        self._close()
        return EXIT_OK

    def stop(self) -> None:
        self._stopping.set()

    def _close(self) -> None:
        if self.results_server is not None:
            self.results_server.stop()
        if self.ops is not None:
            self.ops.stop()
        self.client.close()
        if self.results_client is not None:
            self.results_client.close()


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="resonance bridge", description=__doc__.splitlines()[0] if __doc__ else None)
    add_arguments(p)
    return p


def run(args: argparse.Namespace) -> int:
    """The command: exit 0 when stopped by a signal (or a passing ``--check``), 2 for a mapping that
    cannot be used, 3 for a key the service refuses, 4 for a service ``--check`` cannot reach."""
    try:
        mapping = load_mapping(args.mapping)
    except MappingError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_MAPPING
    configure_logging(args.log_level)
    if args.check:
        with ResonanceClient(mapping.service_url, mapping.service_key, retry=NO_RETRIES,
                             timeout=mapping.service.timeout_s) as client:
            status = check_service(mapping, client, wait=False)
        if status == EXIT_OK:
            print(f"{args.mapping}: {len(mapping.sources)} sources on {len(mapping.filters)} topic filters, "
                  f"their assets and components checked against {mapping.service_url}")
        return status
    try:
        bridge = Bridge(mapping)
    except OSError as exc:
        print(f"resonance bridge: {exc}", file=sys.stderr)
        return EXIT_MAPPING
    except ImportError as exc:  # a Sparkplug B source without protobuf, an OPC UA one without asyncua
        print(f"resonance bridge: the mapping's sources need a library that is not installed ({exc}); install "
              "the bridge's extra: pip install 'resonance[bridge]'", file=sys.stderr)
        return EXIT_MAPPING

    def on_signal(signum: int, frame: FrameType | None) -> None:
        bridge.stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    started = time.monotonic()
    status = bridge.run()
    log.info("stopped after %.0f s", time.monotonic() - started)
    return status


def main(argv: list[str] | None = None) -> int:
    return run(parser().parse_args(argv))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
