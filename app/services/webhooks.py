"""Webhooks: registration under an allow-list, and at-least-once delivery from the outbox (docs/alerts.md).

Every event is written with one ``webhook_deliveries`` row per subscribed webhook, in the
transaction of the measurement that raised it. A dispatcher thread in each worker process
claims due rows and hands each to a small pool of posting threads
(``WEBHOOK_DELIVERY_THREADS``); each post runs outside any transaction under a hard deadline
(``WEBHOOK_TIMEOUT_S``, app.services.webhook_http), and its answer is recorded:
delivered, or retried with exponential backoff until ``WEBHOOK_RETRY_FOR_S`` after the
event, then failed.

A claim takes, in one transaction under a service-wide lock, the oldest due row of each
webhook that has no post in flight anywhere, so a webhook has at most one post in flight in
the whole service and a slow receiver holds one posting thread at a time, never another
webhook's turn. A claim is a lease owned by its token and longer than the deadline by
``LEASE_MARGIN_S``: no one else claims a row while its post can still be running, and a
worker killed while posting leaves its row to be claimed again once the lease ends, so a
receiver may see an event twice (de-duplicate by its id), never zero times. Every finished
post is recorded, even one whose lease has ended; only the claim's owner schedules the
next try or releases it.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from datetime import timedelta
from typing import Any

from sqlalchemy import func, select, text, update
from sqlalchemy.engine import Connection
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from app.config import get_settings
from app.db.models import AlertEvent, Webhook, WebhookDelivery, table_of, utcnow
from app.db.session import sqlite_write_turn, write_turn
from app.observability import WEBHOOK_DELIVERIES
from app.schemas.alerts import (
    WebhookDeliveryPublic,
    WebhookIn,
    WebhookPayload,
    WebhookPublic,
    webhook_url_problem,
)
from app.services import delivery_bell
from app.services.alert_feed import event_public
from app.services.alert_rules import bump_generation
from app.services.errors import Invalid, NotFound
from app.services.tenancy import tenant_row
from app.services.webhook_http import check_url, post
from app.services.webhook_http import verify as verify  # receivers' check, documented under this name

logger = logging.getLogger("app.services.webhooks")
#: Seconds a claim outlasts the post's deadline: the record after the post, a busy database.
LEASE_MARGIN_S = 30.0
_DELIVERIES = table_of(WebhookDelivery)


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
    """The tenant's webhook, or NotFound (another tenant's id is not found either)."""
    row = tenant_row(session, Webhook, tenant, webhook_id)
    if row is None:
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


# --- the payload -----------------------------------------------------------------------------

@dataclass(frozen=True)
class _Due:
    id: int
    webhook_id: str
    url: str
    secret: str
    created_at: Any
    event: AlertEvent
    claim: str


def payload(webhook_id: str, event: AlertEvent) -> bytes:
    body = WebhookPayload(id=event.id, type=event.type, webhook=webhook_id, event=event_public(event))
    return body.model_dump_json().encode()


def lease_s() -> float:
    """How long a claim holds its row: the post's deadline and a margin for recording it."""
    return get_settings().webhook_timeout_s + LEASE_MARGIN_S


def _claim_lock(conn: Connection) -> None:
    """Serialise claims across the service (SQLite: the write turn already does)."""
    if conn.dialect.name == "postgresql":
        conn.execute(text("SELECT pg_advisory_xact_lock(hashtextextended('resonance-webhook-claims', 0))"))


# --- the delivery threads ---------------------------------------------------------------------

class DeliveryWorker:
    """Claims due outbox rows and posts them, from a dispatcher thread and a pool of posting threads.

    ``threads`` posts run at once at most (``WEBHOOK_DELIVERY_THREADS`` by default), each to a
    different webhook.
    """

    #: Seconds between the warnings of a delivery failure that goes on.
    REPEAT_LOG_S = 60.0
    #: Tries, and the first pause between them, to record a finished post while the database is away.
    RECORD_TRIES, RECORD_PAUSE_S = 4, 0.5

    def __init__(self, factory: sessionmaker[Session], poll_s: float = 1.0, threads: int | None = None) -> None:
        self.factory = factory
        self.poll_s = poll_s
        self.threads = threads or get_settings().webhook_delivery_threads
        self.clock = time.monotonic  # replaceable, so the log pacing can be tested without waiting
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="webhook-delivery", daemon=True)
        self._pool = ThreadPoolExecutor(max_workers=self.threads, thread_name_prefix="webhook-post")
        self._lock = threading.Lock()
        #: webhook id → its post in flight from this worker
        self._in_flight: dict[str, Future[str]] = {}

    def start(self) -> DeliveryWorker:
        self._thread.start()
        return self

    def stop(self, timeout: float = 10.0) -> None:
        """Stop claiming, and wait up to ``timeout`` for the posts in flight (each ends by its deadline)."""
        ends = time.monotonic() + timeout
        self._stop.set()
        delivery_bell.ring()
        self._thread.join(timeout)
        with self._lock:
            running = list(self._in_flight.values())
        for future in running:
            try:
                future.result(max(ends - time.monotonic(), 0.0))
            except Exception:  # a post's own failure is recorded by its thread; a slow one is left
                pass
        self._pool.shutdown(wait=False)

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
                delivery_bell.wait(self.poll_s)  # a finished post rings too: its thread is free again

    def round(self) -> int:
        """Claim a due row for each free posting thread (one per webhook) and start posting them;
        how many were started."""
        with self._lock:
            busy = frozenset(self._in_flight)
        free = self.threads - len(busy)
        if free <= 0:
            return 0
        due = self._claim(free, busy)
        for row in due:
            with self._lock:
                self._in_flight[row.webhook_id] = future = self._pool.submit(self.deliver, row)
            future.add_done_callback(self._done)
        return len(due)

    def _done(self, future: Future[str]) -> None:
        with self._lock:
            for hook, running in list(self._in_flight.items()):
                if running is future:
                    del self._in_flight[hook]
        if not future.cancelled() and future.exception() is not None:
            logger.error("webhook delivery failed unexpectedly", exc_info=future.exception())
        delivery_bell.ring()

    def deliver(self, row: _Due) -> str:
        """Post one claimed row and record its answer (whatever happens); the outcome recorded."""
        status, error, final = None, None, False
        problem = webhook_url_problem(row.url)
        if problem is not None:  # stored before URLs were checked this strictly: no try can succeed
            error, final = problem, True
        else:
            try:
                status = post(row.url, row.secret, row.event.id, payload(row.webhook_id, row.event),
                              get_settings().webhook_timeout_s)
                if not 200 <= status < 300:
                    error = f"HTTP {status}"
            except Invalid as exc:  # the allow-list no longer has the host: the operator may restore it
                error = exc.detail
            except Exception as exc:
                error = f"{type(exc).__name__}: {exc}"[:500]
        for attempt in range(self.RECORD_TRIES):
            try:
                return self._record(row, status, error, final)
            except SQLAlchemyError:
                if attempt == self.RECORD_TRIES - 1:
                    logger.exception("webhook %s: the answer to delivery %d could not be recorded; the row is "
                                     "posted again once its lease ends", row.webhook_id, row.id)
                    return "unrecorded"
                time.sleep(self.RECORD_PAUSE_S * 2 ** attempt)
        return "unrecorded"  # pragma: no cover - the loop returns

    def _claim(self, limit: int = 16, busy: frozenset[str] = frozenset()) -> list[_Due]:
        """Claim the oldest due row of up to ``limit`` webhooks with no post in flight (none of ``busy``)."""
        engine = self.factory.kw["bind"]
        now = utcnow()
        table = _DELIVERIES
        pending = table.c.status == "pending"
        free = pending & (table.c.next_attempt_at <= now) & (
            table.c.claimed_until.is_(None) | (table.c.claimed_until < now))
        posting = select(table.c.webhook_id).where(pending, table.c.claimed_until >= now)
        where = free & table.c.webhook_id.not_in(posting)
        if busy:
            where = where & table.c.webhook_id.not_in(sorted(busy))
        first = (select(func.min(table.c.id)).where(where).group_by(table.c.webhook_id)
                 .order_by(func.min(table.c.id)).limit(limit))
        with engine.connect() as conn:  # most rounds find nothing due: they take no lock
            if conn.execute(first).first() is None:
                return []
        token = str(uuid.uuid4())
        with write_turn(engine), engine.begin() as conn:
            _claim_lock(conn)
            ids = list(conn.execute(first).scalars())
            if not ids:
                return []
            conn.execute(update(table).where(table.c.id.in_(ids), free)
                         .values(claim=token, claimed_until=now + timedelta(seconds=lease_s())))
        with self.factory() as session:
            rows = session.execute(
                select(WebhookDelivery, Webhook, AlertEvent)
                .join(Webhook, Webhook.id == WebhookDelivery.webhook_id)
                .join(AlertEvent, AlertEvent.id == WebhookDelivery.event_id)
                .where(WebhookDelivery.claim == token).order_by(WebhookDelivery.id)).all()
            session.expunge_all()
        if len(rows) < len(ids):  # rows whose event went with its asset: nothing left to deliver
            found = [d.id for d, _, _ in rows]
            with write_turn(engine), engine.begin() as conn:
                conn.execute(update(table).where(table.c.claim == token, table.c.id.not_in(found))
                             .values(status="failed", last_error="the event was deleted with its asset",
                                     claim=None, claimed_until=None))
        return [_Due(d.id, h.id, h.url, h.secret, d.created_at, e, token) for d, h, e in rows]

    def _record(self, row: _Due, status: int | None, error: str | None, final: bool = False) -> str:
        """Record one finished post of ``row``; the row's state after it (``delivered``, ``retry``
        for pending, ``failed``).

        The attempt always counts, and a success always marks the row delivered, whoever holds
        it now. A failure schedules the next try (or fails the row for good) only for the
        claim's owner; a post that finished after its lease ended and another worker claimed
        the row leaves that to the new owner.
        """
        settings = get_settings()
        now = utcnow()
        engine = self.factory.kw["bind"]
        table = _DELIVERIES
        with write_turn(engine), engine.begin() as conn:
            current = conn.execute(select(table.c.status, table.c.claim, table.c.attempts)
                                   .where(table.c.id == row.id).with_for_update()).first()
            if current is None:  # the webhook was deleted meanwhile
                return "gone"
            owner = current.claim == row.claim
            attempts = current.attempts + 1
            values: dict[str, Any] = {"attempts": attempts}
            if current.status != "delivered":
                values.update(last_attempt_at=now, last_status=status, last_error=error)
            if owner:
                values.update(claim=None, claimed_until=None)
            if error is None:
                if current.status != "delivered":
                    values.update(status="delivered", delivered_at=now)
            elif owner and current.status == "pending":
                if final or (now - row.created_at).total_seconds() >= settings.webhook_retry_for_s:
                    values["status"] = "failed"
                    logger.warning("webhook %s: delivery %d of event %s failed for good: %s", row.webhook_id,
                                   row.id, row.event.id, error)
                else:
                    delay = min(settings.webhook_retry_base_s * 2 ** (attempts - 1),
                                settings.webhook_retry_max_delay_s)
                    values["next_attempt_at"] = now + timedelta(seconds=delay)
            conn.execute(update(table).where(table.c.id == row.id).values(**values))
        state = values.get("status", current.status)
        outcome = "retry" if state == "pending" else state
        WEBHOOK_DELIVERIES.labels(outcome).inc()
        return outcome


def start_delivery(factory: sessionmaker[Session]) -> DeliveryWorker | None:
    """This process's delivery threads, started (None when ``WEBHOOK_DELIVERY`` is off)."""
    if not get_settings().webhook_delivery:
        return None
    return DeliveryWorker(factory).start()


def webhook_public(row: Webhook) -> WebhookPublic:
    """The webhook as the API answers it (never its secret)."""
    return WebhookPublic(id=row.id, url=row.url, events=row.events, created_at=row.created_at)


def delivery_public(row: WebhookDelivery) -> WebhookDeliveryPublic:
    """One delivery as the API answers it; ``next_attempt_at`` only while it is pending."""
    return WebhookDeliveryPublic(
        id=row.id, event_id=row.event_id, status=row.status, attempts=row.attempts, created_at=row.created_at,
        next_attempt_at=row.next_attempt_at if row.status == "pending" else None,
        last_attempt_at=row.last_attempt_at, last_status=row.last_status, last_error=row.last_error,
        delivered_at=row.delivered_at)
