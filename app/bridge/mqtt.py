"""The bridge's side of the broker (paho-mqtt): a persistent session subscribed at QoS 1, each
message acknowledged only when the bridge says so, and a connection made again with backoff and
jitter whenever it is lost.

paho runs the network in a thread of its own (``loop_start``); :class:`MqttLink` runs a
supervisor thread that connects, waits for the connection to end, and connects again. A message
keeps the *generation* of the connection that brought it: once that connection is gone it is
never acknowledged (the broker sends it again on the next one, with the same packet id, and an
acknowledgement meant for the old copy could otherwise acknowledge a newer message reusing it).
"""

from __future__ import annotations

import logging
import random
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import paho.mqtt.client as paho
from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion
from paho.mqtt.packettypes import PacketTypes
from paho.mqtt.properties import Properties
from paho.mqtt.subscribeoptions import SubscribeOptions

from app.bridge.mapping import Broker
from app.bridge.ops import BridgeMetrics

log = logging.getLogger("app.bridge.mqtt")


@dataclass(frozen=True)
class Incoming:
    """One message from the broker, not yet acknowledged."""

    topic: str
    payload: bytes
    mid: int
    qos: int
    retain: bool
    dup: bool
    generation: int
    received_at: float


class SubscriptionStore:
    """Which filters the broker's session holds, as the bridge last subscribed them (kept in the
    queue file), so that a session resumed with the same filters is not subscribed again: a new
    subscription makes the broker send every retained message once more."""

    def __init__(self, read: Callable[[], set[str]], write: Callable[[Iterable[str]], None]) -> None:
        self.read, self.write = read, write


def jittered(delay: float) -> float:
    """A wait of between half and all of ``delay`` (so that bridges cut off together do not all
    come back at the same instant)."""
    return delay * random.uniform(0.5, 1.0)


class MqttLink:
    """The connection to the broker: :meth:`start` it, :meth:`ack` what is safe, :meth:`publish`
    dead letters, :meth:`stop` it. ``deliver`` is called in paho's thread with every message and
    must return at once."""

    def __init__(self, broker: Broker, filters: Iterable[str], deliver: Callable[[Incoming], None],
                 metrics: BridgeMetrics, subscriptions: SubscriptionStore) -> None:
        self.broker, self.filters = broker, tuple(filters)
        self.deliver, self.metrics, self.subscriptions = deliver, metrics, subscriptions
        self._lock = threading.Lock()
        self._generation = 0
        self._connected = False
        self._lost = threading.Event()
        self._stopping = threading.Event()
        self._ever_connected = False
        self._delay = broker.settings.reconnect_min_s
        self._pending_subscriptions: dict[int, tuple[str, ...]] = {}
        self._subscribed = False
        self._client = self._new_client()
        self._thread = threading.Thread(target=self._supervise, name="bridge-mqtt", daemon=True)

    @property
    def v5(self) -> bool:
        return self.broker.settings.protocol == "5"

    @property
    def connected(self) -> bool:
        with self._lock:
            return self._connected

    @property
    def subscribed(self) -> bool:
        """Connected, and the broker has granted every subscription of this connection (a message
        published before that would not reach a session that did not exist yet)."""
        with self._lock:
            return self._connected and self._subscribed

    def _new_client(self) -> paho.Client:
        s = self.broker.settings
        client = paho.Client(CallbackAPIVersion.VERSION2, client_id=s.client_id,
                             clean_session=None if self.v5 else False,
                             protocol=MQTTProtocolVersion.MQTTv5 if self.v5 else MQTTProtocolVersion.MQTTv311,
                             reconnect_on_failure=False, manual_ack=True)
        if s.username is not None:
            client.username_pw_set(s.username, self.broker.password)
        if self.broker.tls:
            client.tls_set(ca_certs=s.ca_file)
        client.on_connect = self._on_connect
        client.on_disconnect = self._on_disconnect
        client.on_message = self._on_message
        client.on_subscribe = self._on_subscribe
        return client

    # --- the supervisor ----------------------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        """Disconnect (the session stays with the broker, with every message not acknowledged)."""
        self._stopping.set()
        self._lost.set()
        self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive() or self._stopping.is_set()

    def _connect(self) -> None:
        s = self.broker.settings
        if self.v5:
            props = Properties(PacketTypes.CONNECT)
            props.SessionExpiryInterval = s.session_expiry_s
            props.ReceiveMaximum = s.receive_maximum
            self._client.connect(self.broker.host, self.broker.port, s.keepalive_s, clean_start=False,
                                 properties=props)
        else:
            self._client.connect(self.broker.host, self.broker.port, s.keepalive_s)

    def _supervise(self) -> None:
        s = self.broker.settings
        while not self._stopping.is_set():
            with self._lock:
                self._generation += 1
            self._lost.clear()
            try:
                self._connect()
            except (OSError, ValueError) as exc:
                wait = jittered(self._delay)
                log.warning("cannot reach the broker at %s:%s (%s); next attempt in %.1f s", self.broker.host,
                            self.broker.port, exc, wait,
                            extra={"fields": {"broker": f"{self.broker.host}:{self.broker.port}"}})
                self._delay = min(self._delay * 2, s.reconnect_max_s)
                self._stopping.wait(wait)
                continue
            self._client.loop_start()
            self._lost.wait()
            if self._stopping.is_set():
                self._client.disconnect()
                self._client.loop_stop()
                break
            self._client.loop_stop()
            wait = jittered(self._delay)
            log.warning("the connection to the broker was lost; next attempt in %.1f s", wait,
                        extra={"fields": {"broker": f"{self.broker.host}:{self.broker.port}"}})
            self._delay = min(self._delay * 2, s.reconnect_max_s)
            self._stopping.wait(wait)
        with self._lock:
            self._connected = False
        self.metrics.connected.set(0)

    # --- paho's callbacks (its network thread) -------------------------------------------------------
    def _on_connect(self, client: paho.Client, userdata: Any, flags: Any, reason: Any, properties: Any) -> None:
        if reason.is_failure:
            log.error("the broker refused the connection: %s", reason,
                      extra={"fields": {"broker": f"{self.broker.host}:{self.broker.port}"}})
            self._lost.set()
            return
        session_present = bool(getattr(flags, "session_present", False))
        with self._lock:
            self._connected = True
            again = self._ever_connected
            self._ever_connected = True
        self._delay = self.broker.settings.reconnect_min_s
        self.metrics.connected.set(1)
        if again:
            self.metrics.reconnects.inc()
        log.info("connected to the broker at %s:%s (%s session)", self.broker.host, self.broker.port,
                 "resumed" if session_present else "new",
                 extra={"fields": {"broker": f"{self.broker.host}:{self.broker.port}",
                                   "session_present": session_present}})
        self._subscribe(client, session_present)

    def _subscribe(self, client: paho.Client, session_present: bool) -> None:
        wanted = set(self.filters)
        held = self.subscriptions.read() if session_present else set()
        new = [f for f in self.filters if f not in held]
        gone = sorted(held - wanted)
        if gone:
            client.unsubscribe(gone)
        with self._lock:
            self._pending_subscriptions.clear()
            self._subscribed = not new
        if new:
            options: Any = SubscribeOptions(qos=1, retainHandling=SubscribeOptions.RETAIN_SEND_IF_NEW_SUB) \
                if self.v5 else 1
            # the SUBACK is read by this thread (paho's), once this callback has returned
            result, mid = client.subscribe([(f, options) for f in new])
            if mid is not None:
                with self._lock:
                    self._pending_subscriptions[mid] = tuple(new)
        self.subscriptions.write(self.filters)

    def _on_subscribe(self, client: paho.Client, userdata: Any, mid: int, reasons: list[Any], properties: Any) -> None:
        with self._lock:
            filters = self._pending_subscriptions.pop(mid, ())
            self._subscribed = not self._pending_subscriptions
        for f, reason in zip(filters, reasons, strict=False):
            if reason.is_failure:
                log.error("the broker refused the subscription to %r: %s", f, reason, extra={"fields": {"topic": f}})
            elif int(reason.value) < 1:
                log.warning("the broker granted %r at QoS 0 only: its messages are not acknowledged and may be "
                            "lost", f, extra={"fields": {"topic": f}})

    def _on_disconnect(self, client: paho.Client, userdata: Any, flags: Any, reason: Any, properties: Any) -> None:
        with self._lock:
            self._generation += 1
            self._connected = False
            self._subscribed = False
        self.metrics.connected.set(0)
        self._lost.set()

    def _on_message(self, client: paho.Client, userdata: Any, message: paho.MQTTMessage) -> None:
        with self._lock:
            generation = self._generation
        self.deliver(Incoming(message.topic, bytes(message.payload), message.mid, message.qos, bool(message.retain),
                              bool(message.dup), generation, time.time()))

    # --- for the other threads ----------------------------------------------------------------------
    def ack(self, message: Incoming) -> bool:
        """Acknowledge ``message`` to the broker, if the connection that brought it is still up
        (else the broker sends it again; ``False``)."""
        if message.qos == 0:
            return True
        with self._lock:
            if message.generation != self._generation or not self._connected:
                return False
            self._client.ack(message.mid, message.qos)
        return True

    def publish(self, topic: str, payload: bytes, qos: int = 1, retain: bool = False) -> paho.MQTTMessageInfo:
        """Publish (at QoS 1 by default: paho keeps the message while the connection is down and
        sends it on the next); the answer says when the broker has it (``wait_for_publish``)."""
        return self._client.publish(topic, payload, qos=qos, retain=retain)
