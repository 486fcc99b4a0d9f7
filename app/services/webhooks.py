"""Webhooks: registration under an allow-list, and at-least-once delivery from the outbox (docs/alerts.md).

Every event is written with one ``webhook_deliveries`` row per subscribed webhook, in the
transaction of the measurement that raised it. A delivery thread in each worker process
claims due rows (one statement that only takes rows nobody holds, so two workers never
post the same row at once), posts each outside any transaction, and records the answer:
delivered, or retried with exponential backoff until ``WEBHOOK_RETRY_FOR_SECONDS`` after the
event, then failed. A claim is a lease: a worker killed while posting leaves its rows to be
claimed again once the lease ends, so a receiver may see an event twice (de-duplicate by
its id), never zero times.
"""

from __future__ import annotations

import hashlib
import hmac
import http.client
import ipaddress
import logging
import ssl
import threading
import time
import uuid
from dataclasses import dataclass
from datetime import timedelta
from typing import Any
from urllib.parse import urlsplit

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session, sessionmaker

from app.config import get_settings
from app.db.models import AlertEvent, Webhook, WebhookDelivery, table_of, utcnow
from app.db.session import sqlite_write_turn, write_turn
from app.observability import WEBHOOK_DELIVERIES
from app.schemas.alerts import WebhookIn, WebhookPayload
from app.services import delivery_bell
from app.services.alerts import bump_generation, event_public
from app.services.errors import Invalid, NotFound

logger = logging.getLogger("app.services.webhooks")
SIGNATURE_HEADER = "X-Resonance-Signature"
EVENT_ID_HEADER = "X-Resonance-Event-Id"
BATCH = 16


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
    """Invalid (422 at ``url``) unless ``url`` is http(s) on a host of the allow-list."""
    loc: list[str | int] = ["url"]
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise Invalid.at(loc, "the URL must be http:// or https:// with a host")
    if parts.username or parts.password:
        raise Invalid.at(loc, "the URL must not carry credentials")
    try:
        port = parts.port or (443 if parts.scheme == "https" else 80)
    except ValueError:
        raise Invalid.at(loc, "the URL's port is not a number") from None
    host = parts.hostname.lower()
    hosts = allowed_hosts()
    if not hosts:
        raise Invalid.at(loc, "no webhook host is allowed: the operator lists them in WEBHOOK_ALLOWED_HOSTS")
    if not any(_same_host(host, h) and (p is None or p == port) for h, p in hosts):
        raise Invalid.at(loc, f"host {host}:{port} is not in WEBHOOK_ALLOWED_HOSTS")


# --- registration -----------------------------------------------------------------------------

def create_webhook(session: Session, tenant: str, body: WebhookIn) -> Webhook:
    check_url(body.url)
    row = Webhook(id=str(uuid.uuid4()), tenant=tenant, url=body.url, secret=body.secret,
                  events=sorted(set(body.events)), created_at=utcnow())
    with sqlite_write_turn(session):
        session.add(row)
        bump_generation(session, tenant)
        session.commit()
    return row


def get_webhook(session: Session, tenant: str, webhook_id: str) -> Webhook:
    row = session.get(Webhook, webhook_id)
    if row is None or row.tenant != tenant:
        raise NotFound(f"webhook {webhook_id!r} does not exist")
    return row


def list_webhooks(session: Session, tenant: str, limit: int, offset: int) -> tuple[list[Webhook], int]:
    where = Webhook.tenant == tenant
    total = session.scalar(select(func.count()).select_from(Webhook).where(where))
    rows = session.scalars(select(Webhook).where(where).order_by(Webhook.created_at, Webhook.id)
                           .limit(limit).offset(offset)).all()
    return list(rows), int(total or 0)


def delete_webhook(session: Session, tenant: str, webhook_id: str) -> None:
    row = get_webhook(session, tenant, webhook_id)
    with sqlite_write_turn(session):
        session.delete(row)
        bump_generation(session, tenant)
        session.commit()


def list_deliveries(session: Session, tenant: str, webhook_id: str, limit: int,
                    offset: int) -> tuple[list[WebhookDelivery], int]:
    get_webhook(session, tenant, webhook_id)
    where = WebhookDelivery.webhook_id == webhook_id
    total = session.scalar(select(func.count()).select_from(WebhookDelivery).where(where))
    rows = session.scalars(select(WebhookDelivery).where(where).order_by(WebhookDelivery.id)
                           .limit(limit).offset(offset)).all()
    return list(rows), int(total or 0)


# --- signing and posting ----------------------------------------------------------------------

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


@dataclass(frozen=True)
class _Due:
    id: int
    webhook_id: str
    url: str
    secret: str
    attempts: int
    created_at: Any
    event: AlertEvent
    claim: str


def payload(webhook_id: str, event: AlertEvent) -> bytes:
    body = WebhookPayload(id=event.id, type=event.type, webhook=webhook_id, event=event_public(event))
    return body.model_dump_json().encode()


def post(url: str, secret: str, event_id: str, body: bytes, timeout: float) -> int:
    """POST ``body`` to ``url`` signed; the HTTP status (redirects are not followed)."""
    check_url(url)
    parts = urlsplit(url)
    host = parts.hostname
    if host is None:  # check_url refuses such a URL; this keeps the type honest
        raise ValueError(f"webhook URL {url!r} has no host")
    path = (parts.path or "/") + (f"?{parts.query}" if parts.query else "")
    if parts.scheme == "https":
        conn: http.client.HTTPConnection = http.client.HTTPSConnection(
            host, parts.port, timeout=timeout, context=ssl.create_default_context())
    else:
        conn = http.client.HTTPConnection(host, parts.port, timeout=timeout)
    try:
        conn.request("POST", path, body=body, headers={
            "Content-Type": "application/json", "User-Agent": "resonance-webhooks",
            EVENT_ID_HEADER: event_id, SIGNATURE_HEADER: sign(secret, int(time.time()), body)})
        response = conn.getresponse()
        response.read(64 * 1024)
        return response.status
    finally:
        conn.close()


# --- the delivery thread ----------------------------------------------------------------------

class DeliveryWorker:
    """Claims due outbox rows and posts them, in a daemon thread of this process."""

    #: Seconds between the warnings of a delivery failure that goes on.
    REPEAT_LOG_S = 60.0

    def __init__(self, factory: sessionmaker[Session], poll_s: float = 1.0) -> None:
        self.factory = factory
        self.poll_s = poll_s
        self.clock = time.monotonic  # replaceable, so the log pacing can be tested without waiting
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="webhook-delivery", daemon=True)

    def start(self) -> DeliveryWorker:
        self._thread.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        self._stop.set()
        delivery_bell.ring()
        self._thread.join(timeout)

    def _run(self) -> None:
        """Rounds until stopped. A failure (the database out of reach, say) is logged with its
        traceback once, then as a one-line warning at most every ``REPEAT_LOG_S`` while it lasts,
        and its end once: a round runs every ``poll_s``, and an outage must not flood the log."""
        failing_since: float | None = None
        last_logged = 0.0
        while not self._stop.is_set():
            try:
                done = self.round()
            except Exception as exc:
                now = self.clock()
                if failing_since is None:
                    logger.exception("webhook delivery round failed")
                    failing_since = last_logged = now
                elif now - last_logged >= self.REPEAT_LOG_S:
                    logger.warning("webhook delivery still failing after %.0f s: %s", now - failing_since,
                                   f"{type(exc).__name__}: {exc}".splitlines()[0])
                    last_logged = now
                done = 0
            else:
                if failing_since is not None:
                    logger.info("webhook delivery recovered after %.0f s", self.clock() - failing_since)
                    failing_since = None
            if done == 0:
                delivery_bell.wait(self.poll_s)

    def round(self) -> int:
        """Claim and post one batch of due rows; how many were posted."""
        due = self._claim()
        settings = get_settings()
        for row in due:
            if self._stop.is_set():
                break
            status, error = None, None
            try:
                status = post(row.url, row.secret, row.event.id, payload(row.webhook_id, row.event),
                              settings.webhook_timeout_seconds)
                if not 200 <= status < 300:
                    error = f"HTTP {status}"
            except Invalid as exc:
                error = exc.detail
            except (OSError, http.client.HTTPException) as exc:
                error = f"{type(exc).__name__}: {exc}"[:500]
            self._record(row, status, error)
        return len(due)

    def _claim(self) -> list[_Due]:
        engine = self.factory.kw["bind"]
        now = utcnow()
        free = (WebhookDelivery.status == "pending") & (WebhookDelivery.next_attempt_at <= now) & (
            WebhookDelivery.claimed_until.is_(None) | (WebhookDelivery.claimed_until < now))
        with self.factory() as session:
            ids = session.scalars(select(WebhookDelivery.id).where(free).order_by(WebhookDelivery.id)
                                  .limit(BATCH)).all()
        if not ids:
            return []
        token = str(uuid.uuid4())
        lease = timedelta(seconds=get_settings().webhook_timeout_seconds * BATCH + 30)
        with write_turn(engine), engine.begin() as conn:
            table = table_of(WebhookDelivery)
            conn.execute(update(table).where(table.c.id.in_(ids), free).values(claim=token, claimed_until=now + lease))
        with self.factory() as session:
            rows = session.execute(
                select(WebhookDelivery, Webhook, AlertEvent)
                .join(Webhook, Webhook.id == WebhookDelivery.webhook_id)
                .join(AlertEvent, AlertEvent.id == WebhookDelivery.event_id)
                .where(WebhookDelivery.claim == token).order_by(WebhookDelivery.id)).all()
            session.expunge_all()
        if len(rows) < len(ids):  # rows whose event went with its asset: nothing left to deliver
            table = table_of(WebhookDelivery)
            found = [d.id for d, _, _ in rows]
            with write_turn(engine), engine.begin() as conn:
                conn.execute(update(table).where(table.c.claim == token, table.c.id.not_in(found))
                             .values(status="failed", last_error="the event was deleted with its asset",
                                     claim=None, claimed_until=None))
        return [_Due(d.id, h.id, h.url, h.secret, d.attempts, d.created_at, e, token) for d, h, e in rows]

    def _record(self, row: _Due, status: int | None, error: str | None) -> None:
        settings = get_settings()
        now = utcnow()
        attempts = row.attempts + 1
        values: dict[str, Any] = {"attempts": attempts, "last_attempt_at": now, "last_status": status,
                                  "last_error": error, "claim": None, "claimed_until": None}
        if error is None:
            values.update(status="delivered", delivered_at=now)
            outcome = "delivered"
        elif (now - row.created_at).total_seconds() >= settings.webhook_retry_for_seconds:
            values["status"] = outcome = "failed"
            logger.warning("webhook %s: delivery %d of event %s failed for good: %s", row.webhook_id, row.id,
                           row.event.id, error)
        else:
            delay = min(settings.webhook_retry_base_seconds * 2 ** (attempts - 1),
                        settings.webhook_retry_max_delay_seconds)
            values["next_attempt_at"] = now + timedelta(seconds=delay)
            outcome = "retry"
        WEBHOOK_DELIVERIES.labels(outcome).inc()
        engine = self.factory.kw["bind"]
        table = table_of(WebhookDelivery)
        with write_turn(engine), engine.begin() as conn:
            conn.execute(update(table).where(table.c.id == row.id, table.c.claim == row.claim).values(**values))


def start_delivery(factory: sessionmaker[Session]) -> DeliveryWorker | None:
    """This process's delivery thread, started (None when ``WEBHOOK_DELIVERY`` is off)."""
    if not get_settings().webhook_delivery:
        return None
    return DeliveryWorker(factory).start()
