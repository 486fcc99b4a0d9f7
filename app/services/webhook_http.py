"""The outbound side of webhooks: the allow-list, signing, and one POST under a hard deadline.

:func:`post` bounds the whole exchange (name resolution, connect, TLS handshake, sending the
request, and receiving the status line, the headers and the body) by one wall-clock deadline
on the monotonic clock. Socket timeouts apply per operation, so a receiver that sends a byte
just before each one expires would hold a post for ever; here a timer shuts the socket down
when the deadline passes, which ends any read or write in progress at once, and whatever the
post was doing then becomes :class:`DeadlineExceeded` (docs/alerts.md, "Delivery").

Why ``http.client`` and not httpx (a dependency): httpx's timeouts are per operation too, so it
cannot bound the whole exchange. Measured on loopback against a receiver that answers a complete
``200 OK`` one byte every 0.1 s (tests/webhook_receivers.py's ``DrippingReceiver``): httpx with
``timeout=1.0`` returned after 9.64 s (2.42 s when only the body drips), :func:`post` with a 1 s
deadline raised :class:`DeadlineExceeded` after 1.01 s in both cases; a receiver that drips for
ever holds an httpx post for ever. Running httpx's async client under ``asyncio.wait_for`` would
bound it, but it names its failures after its own exceptions (``ConnectError`` where this says
``ConnectionRefusedError``), which the delivery rows store as ``last_error``. The one private name
used, ``HTTPConnection._create_connection``, is checked in tests/test_pins.py.
"""

from __future__ import annotations

import hashlib
import hmac
import http.client
import ipaddress
import logging
import socket
import ssl
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Any
from urllib.parse import urlsplit

from app.config import get_settings
from app.schemas.alerts import webhook_url_problem
from app.services.errors import Invalid

logger = logging.getLogger("app.services.webhooks")
SIGNATURE_HEADER = "X-Resonance-Signature"
EVENT_ID_HEADER = "X-Resonance-Event-Id"
#: The most of a receiver's answer that is read (its status is what counts).
MAX_ANSWER_BYTES = 64 * 1024

#: Name resolution, waited for at most until the post's deadline. A lookup that outlives it
#: finishes here in the background (bounded by the system resolver's own timeouts).
_RESOLVER = ThreadPoolExecutor(max_workers=4, thread_name_prefix="webhook-resolve")


class DeadlineExceeded(TimeoutError):
    """The receiver's complete answer did not arrive within the post's deadline."""


# --- the allow-list ---------------------------------------------------------------------------

def _host_port(text: str) -> tuple[str, int | None]:
    """``host``, ``host:port``, ``[v6]``, ``[v6]:port`` or a bare IPv6 address → (host, port or None)."""
    text = text.strip().lower()
    if text.startswith("["):
        host, _, rest = text[1:].partition("]")
        return host, int(rest[1:]) if rest.startswith(":") and rest[1:] else None
    if text.count(":") == 1:
        host, port = text.split(":")
        return host, int(port)
    return text, None


def allowed_hosts(raw: str | None = None) -> list[tuple[str, int | None]]:
    raw = get_settings().webhook_allowed_hosts if raw is None else raw
    out = []
    for item in raw.split(","):
        if item.strip():
            try:
                out.append(_host_port(item))
            except ValueError:
                logger.warning("WEBHOOK_ALLOWED_HOSTS entry %r is not host or host:port; ignored", item)
    return out


def _same_host(a: str, b: str) -> bool:
    try:
        return ipaddress.ip_address(a) == ipaddress.ip_address(b)
    except ValueError:
        return a == b


def check_url(url: str) -> None:
    """Invalid (422 at ``url``) unless ``url`` is a well-formed http(s) URL on a host of the allow-list."""
    loc: list[str | int] = ["url"]
    problem = webhook_url_problem(url)
    if problem is not None:
        raise Invalid.at(loc, problem)
    parts = urlsplit(url)
    port = parts.port or (443 if parts.scheme == "https" else 80)
    host = (parts.hostname or "").lower()
    hosts = allowed_hosts()
    if not hosts:
        raise Invalid.at(loc, "no webhook host is allowed: the operator lists them in WEBHOOK_ALLOWED_HOSTS")
    if not any(_same_host(host, h) and (p is None or p == port) for h, p in hosts):
        raise Invalid.at(loc, f"host {host}:{port} is not in WEBHOOK_ALLOWED_HOSTS")


# --- signing ----------------------------------------------------------------------------------

def sign(secret: str, timestamp: int, body: bytes) -> str:
    """The signature header's value: ``t=<unix>,v1=<hex HMAC-SHA256 of "<t>.<body>">``."""
    mac = hmac.new(secret.encode(), f"{timestamp}.".encode() + body, hashlib.sha256).hexdigest()
    return f"t={timestamp},v1={mac}"


def verify(secret: str, header: str, body: bytes, tolerance_s: float = 300.0, now: float | None = None) -> bool:
    """Whether ``header`` signs ``body`` with ``secret`` within ``tolerance_s`` of ``now`` (receivers' side)."""
    parts = dict(p.split("=", 1) for p in header.split(",") if "=" in p)
    try:
        t = int(parts["t"])
    except (KeyError, ValueError):
        return False
    if abs((time.time() if now is None else now) - t) > tolerance_s:
        return False
    return hmac.compare_digest(sign(secret, t, body), f"t={t},v1={parts.get('v1', '')}")


# --- one post under a deadline ----------------------------------------------------------------

class _Attempt:
    """One POST's deadline: connects within it, and shuts its socket down when it passes."""

    def __init__(self, deadline_s: float) -> None:
        self.deadline_s = deadline_s
        self.ends = time.monotonic() + deadline_s
        self._lock = threading.Lock()
        #: a second descriptor of the connected socket, ours until :meth:`finish`: TLS wraps the
        #: socket into another object, and the client may close its own descriptor early
        self._handle: socket.socket | None = None
        self.cut = False
        self.finished = False

    def remaining(self) -> float:
        left = self.ends - time.monotonic()
        if left <= 0:
            raise self.exceeded()
        return left

    def exceeded(self) -> DeadlineExceeded:
        return DeadlineExceeded(f"no complete answer within the {self.deadline_s:g} s deadline")

    def resolve(self, host: str, port: int) -> list[Any]:
        try:
            ipaddress.ip_address(host)
            return socket.getaddrinfo(host, port, 0, socket.SOCK_STREAM, 0, socket.AI_NUMERICHOST)
        except ValueError:
            pass
        lookup = _RESOLVER.submit(socket.getaddrinfo, host, port, 0, socket.SOCK_STREAM)
        try:
            return lookup.result(timeout=self.remaining())
        except FutureTimeout:
            raise self.exceeded() from None

    def connect(self, addresses: list[Any]) -> socket.socket:
        """A connected socket to the first of ``addresses`` that answers in time."""
        error: OSError = self.exceeded()
        for family, kind, proto, _, address in addresses:
            sock = socket.socket(family, kind, proto)
            try:
                sock.settimeout(self.remaining())  # per operation: never beyond the deadline
                sock.connect(address)
            except OSError as exc:
                sock.close()
                error = exc
                continue
            with self._lock:
                if self.cut:
                    sock.close()
                    raise self.exceeded()
                self._handle = sock.dup()
            return sock
        raise error

    def shut(self) -> None:
        """At the deadline: end any read or write in progress on the post's socket."""
        with self._lock:
            if self.finished:
                return
            self.cut = True
            if self._handle is not None:
                try:
                    self._handle.shutdown(socket.SHUT_RDWR)  # acts on the socket, whichever descriptor
                except OSError:
                    pass

    def finish(self) -> bool:
        """Stop the clock; whether the post ended within its deadline."""
        with self._lock:
            self.finished = True
            if self._handle is not None:
                self._handle.close()
                self._handle = None
            return not self.cut


def post(url: str, secret: str, event_id: str, body: bytes, deadline_s: float) -> int:
    """POST ``body`` to ``url`` signed; the HTTP status (redirects are not followed).

    Raises :class:`DeadlineExceeded` unless the whole answer arrived within ``deadline_s``,
    :class:`~app.services.errors.Invalid` for a URL the allow-list refuses, ``OSError`` or
    ``http.client.HTTPException`` for a refused connection or a malformed answer.
    """
    check_url(url)
    parts = urlsplit(url)
    host = parts.hostname or ""
    port = parts.port or (443 if parts.scheme == "https" else 80)
    path = (parts.path or "/") + (f"?{parts.query}" if parts.query else "")
    attempt = _Attempt(deadline_s)
    timer = threading.Timer(deadline_s, attempt.shut)
    timer.daemon = True
    timer.start()
    conn: http.client.HTTPConnection | None = None
    try:
        addresses = attempt.resolve(host, port)
        if parts.scheme == "https":
            conn = http.client.HTTPSConnection(host, port, timeout=deadline_s, context=ssl.create_default_context())
        else:
            conn = http.client.HTTPConnection(host, port, timeout=deadline_s)
        conn._create_connection = lambda *_: attempt.connect(addresses)  # type: ignore[attr-defined]
        conn.request("POST", path, body=body, headers={
            "Content-Type": "application/json", "User-Agent": "resonance-webhooks",
            EVENT_ID_HEADER: event_id, SIGNATURE_HEADER: sign(secret, int(time.time()), body)})
        response = conn.getresponse()
        response.read(MAX_ANSWER_BYTES)
        if not attempt.finish():  # the read ended because the deadline cut it short
            raise attempt.exceeded()
        return response.status
    except (OSError, http.client.HTTPException):
        if not attempt.finish():
            raise attempt.exceeded() from None
        raise
    finally:
        attempt.finish()
        timer.cancel()
        if conn is not None:
            conn.close()
