"""The delivery threads (app.services.webhooks.DeliveryWorker): how the loop logs a failure that lasts;
posts under a hard deadline against a dripping receiver on loopback; claims that two workers
on one database never share; and answers recorded whoever holds the row."""

from __future__ import annotations

import itertools
import logging
import time
from collections.abc import Callable, Iterator
from datetime import timedelta

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select, update

from app.db.models import Webhook, WebhookDelivery, utcnow
from app.db.session import get_engine, get_sessionmaker
from app.services.webhook_http import DeadlineExceeded, post
from app.services.webhooks import DeliveryWorker
from tests.factories import asset_body, plate_measurements
from tests.helpers import clear_caches
from tests.webhook_receivers import DrippingReceiver, Receiver


class _Flaky(DeliveryWorker):
    """A worker whose rounds fail ``failures`` times, then succeed once and stop the loop."""

    def __init__(self, failures: int) -> None:
        super().__init__(factory=None, poll_s=0.0)  # type: ignore[arg-type]  # round() never opens a session
        self.failures = failures
        self.rounds = 0

    def round(self) -> int:
        self.rounds += 1
        if self.rounds <= self.failures:
            raise ConnectionError("database is down\nsecond line of detail")
        self._stop.set()
        return 1


def test_a_lasting_failure_is_logged_once_with_its_traceback_then_paced_then_its_end(caplog):
    worker = _Flaky(failures=6)
    worker.REPEAT_LOG_S = 2.5
    ticks = itertools.count(1)
    worker.clock = lambda: float(next(ticks))  # one second per reading of the clock
    with caplog.at_level(logging.INFO, logger="app.services.webhooks"):
        worker._run()  # in this thread: the loop ends when the seventh round succeeds
    records = [r for r in caplog.records if r.name == "app.services.webhooks"]
    assert worker.rounds == 7
    # failures at t = 1..6: the first logs its traceback, t = 4 is 3 s after it (≥ 2.5), the rest are quiet
    assert [(r.levelno, r.exc_info is not None) for r in records] == [
        (logging.ERROR, True), (logging.WARNING, False), (logging.INFO, False)]
    assert records[1].getMessage() == "webhook delivery still failing after 3 s: ConnectionError: database is down"
    assert records[2].getMessage() == "webhook delivery recovered after 6 s"


def test_a_single_failure_is_logged_with_its_traceback_and_its_recovery(caplog):
    worker = _Flaky(failures=1)
    with caplog.at_level(logging.INFO, logger="app.services.webhooks"):
        worker._run()
    levels = [r.levelno for r in caplog.records if r.name == "app.services.webhooks"]
    assert levels == [logging.ERROR, logging.INFO]


# --- posting under a deadline, claiming, recording (docs/alerts.md, "Delivery") -------------------

SECRET = "s3cret-for-the-test-receiver"
CRACK = {"crack_mean_m": {"at_least": 0.0101}}
KEYS = {"acme": "k-acme", "zeta": "k-zeta"}


@pytest.fixture
def tenants(database_url: str, monkeypatch: pytest.MonkeyPatch) -> Iterator[TestClient]:
    """Two tenants, loopback allowed, a 2 s deadline, and no delivery thread but the tests' own."""
    monkeypatch.setenv("PHM_API_KEYS", ",".join(f"{t}:{k}" for t, k in KEYS.items()))
    monkeypatch.setenv("WEBHOOK_ALLOWED_HOSTS", "127.0.0.1")
    monkeypatch.setenv("WEBHOOK_DELIVERY", "false")
    monkeypatch.setenv("WEBHOOK_TIMEOUT_S", "2")
    monkeypatch.setenv("WEBHOOK_RETRY_BASE_S", "60")  # no second try within a test
    clear_caches()
    from app.main import create_app

    with TestClient(create_app()) as client:
        yield client


@pytest.fixture
def dripping() -> Iterator[DrippingReceiver]:
    receiver = DrippingReceiver(interval=0.5)
    yield receiver
    receiver.close()


@pytest.fixture
def prompt() -> Iterator[Receiver]:
    receiver = Receiver()
    yield receiver
    receiver.close()


def _event_for(client: TestClient, tenant: str, url: str) -> str:
    """A webhook of ``tenant`` at ``url`` with one raised event to deliver; the webhook's id."""
    headers = {"X-API-Key": KEYS[tenant]}
    hook = client.post("/v1/webhooks", json={"url": url, "secret": SECRET}, headers=headers)
    assert hook.status_code == 201, hook.text
    aid = client.post("/v1/assets", json=asset_body(n_particles=200), headers=headers).json()["id"]
    rule = client.post("/v1/alert-rules", json={"asset_id": aid, "condition": CRACK}, headers=headers)
    assert rule.status_code == 201, rule.text
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(2)}, headers=headers)
    assert r.status_code == 200, r.text
    return hook.json()["id"]


def _row(webhook_id: str) -> WebhookDelivery:
    with get_sessionmaker()() as session:
        (row,) = session.scalars(select(WebhookDelivery).where(WebhookDelivery.webhook_id == webhook_id)).all()
        session.expunge(row)
        return row


def _wait(condition: Callable[[], bool], timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError("not within the time the test waits")
        time.sleep(0.05)


def _expire_claim(webhook_id: str) -> None:
    """As if the claim's lease had ended (a worker stalled longer than the lease)."""
    with get_engine().begin() as conn:
        conn.execute(update(WebhookDelivery).where(WebhookDelivery.webhook_id == webhook_id)
                     .values(claimed_until=utcnow() - timedelta(seconds=1)))


@pytest.mark.parametrize("prompt_status", [False, True], ids=["status-line-drips", "body-drips"])
def test_a_post_to_a_dripping_receiver_ends_at_its_deadline(monkeypatch, prompt_status):
    monkeypatch.setenv("WEBHOOK_ALLOWED_HOSTS", "127.0.0.1")
    clear_caches()
    receiver = DrippingReceiver(interval=0.5, prompt_status=prompt_status)
    try:
        start = time.monotonic()
        with pytest.raises(DeadlineExceeded):
            post(receiver.url, SECRET, "event-1", b"{}", deadline_s=1.0)
        assert time.monotonic() - start < 10.0  # the whole answer would take ~35 s at this pace
        _wait(lambda: len(receiver.ended) == 1)
        sent, cut = receiver.ended[0]
        assert cut and sent < len(receiver.ANSWER)
    finally:
        receiver.close()
        clear_caches()


def test_a_dripping_receiver_costs_one_failed_try_and_another_tenants_delivery_goes_through_meanwhile(
        tenants, dripping, prompt):
    slow = _event_for(tenants, "acme", dripping.url)  # the older row: claimed first
    fast = _event_for(tenants, "zeta", prompt.url)
    worker = DeliveryWorker(get_sessionmaker(), poll_s=0.05).start()
    try:
        dripping.wait_open()
        prompt.wait_for(1)
        assert dripping.open == 1  # zeta's event arrived while acme's receiver was still dripping
        _wait(lambda: _row(slow).attempts == 1)
        _wait(lambda: len(dripping.ended) == 1)
    finally:
        worker.stop()
    row = _row(slow)
    assert row.status == "pending" and row.attempts == 1 and row.last_status is None
    assert "deadline" in (row.last_error or "")
    assert row.next_attempt_at > row.last_attempt_at  # retried later
    assert row.claim is None and row.claimed_until is None
    assert dripping.connections == 1 and dripping.ended[0][1]  # posted once, cut short
    other = _row(fast)
    assert other.status == "delivered" and other.attempts == 1 and other.last_status == 204
    assert len(prompt.received) == 1


def test_two_workers_on_one_database_never_post_to_a_receiver_at_once(tenants, dripping, prompt):
    slow = _event_for(tenants, "acme", dripping.url)
    first, second = DeliveryWorker(get_sessionmaker(), poll_s=0.05), DeliveryWorker(get_sessionmaker(), poll_s=0.05)
    first.start()
    try:
        dripping.wait_open()
        assert second._claim() == []  # the row is held while its post can still run
        fast = _event_for(tenants, "zeta", prompt.url)
        second.start()  # both workers poll now; the second takes the other webhook's row
        prompt.wait_for(1)
        _wait(lambda: _row(slow).attempts == 1)
        assert second._claim() == [] and first._claim() == []  # the retry is not due yet
        with get_engine().begin() as conn:  # make it due: whichever worker claims it posts it again
            conn.execute(update(WebhookDelivery).where(WebhookDelivery.webhook_id == slow)
                         .values(next_attempt_at=utcnow()))
        _wait(lambda: _row(slow).attempts == 2)
        _wait(lambda: len(dripping.ended) == 2)
    finally:
        first.stop()
        second.stop()
    assert dripping.connections == 2 and dripping.most_open == 1  # one after the other, never at once
    assert _row(slow).status == "pending" and _row(fast).status == "delivered"
    assert len(prompt.received) == 1


def test_a_post_that_outlives_its_lease_is_still_recorded(tenants, prompt):
    hook = _event_for(tenants, "acme", prompt.url)
    worker = DeliveryWorker(get_sessionmaker())
    (row,) = worker._claim()
    _expire_claim(hook)  # nobody claimed it again
    assert worker._record(row, None, "TimeoutError: slow") == "retry"
    stored = _row(hook)
    assert stored.attempts == 1 and stored.status == "pending" and stored.last_error == "TimeoutError: slow"
    assert stored.next_attempt_at > stored.last_attempt_at and stored.claim is None


def test_a_stale_claimer_counts_its_try_but_cannot_undo_the_new_owners_claim(tenants, prompt):
    hook = _event_for(tenants, "acme", prompt.url)
    stale, owner = DeliveryWorker(get_sessionmaker()), DeliveryWorker(get_sessionmaker())
    (old,) = stale._claim()
    _expire_claim(hook)
    (new,) = owner._claim()
    assert new.claim != old.claim and new.id == old.id
    assert stale._record(old, None, "TimeoutError: slow") == "retry"
    held = _row(hook)
    assert held.attempts == 1 and held.claim == new.claim and held.status == "pending"
    assert owner._claim() == [] and stale._claim() == []  # still the owner's
    assert owner._record(new, 204, None) == "delivered"
    done = _row(hook)
    assert done.status == "delivered" and done.attempts == 2 and done.claim is None and done.last_status == 204


def test_a_late_success_is_kept_when_the_new_owner_then_fails(tenants, prompt):
    hook = _event_for(tenants, "acme", prompt.url)
    stale, owner = DeliveryWorker(get_sessionmaker()), DeliveryWorker(get_sessionmaker())
    (old,) = stale._claim()
    _expire_claim(hook)
    (new,) = owner._claim()
    assert stale._record(old, 204, None) == "delivered"  # the receiver has the event
    assert owner._record(new, None, "ConnectionResetError") == "delivered"
    done = _row(hook)
    assert done.status == "delivered" and done.attempts == 2 and done.last_status == 204
    assert done.last_error is None and done.claim is None


def test_a_stored_url_that_is_no_longer_acceptable_fails_at_once(tenants, prompt):
    hook = _event_for(tenants, "acme", prompt.url)
    with get_engine().begin() as conn:  # as stored before URLs were checked strictly
        conn.execute(update(Webhook).where(Webhook.id == hook).values(url=prompt.url + " x"))
    worker = DeliveryWorker(get_sessionmaker())
    (row,) = worker._claim()
    assert worker.deliver(row) == "failed"
    stored = _row(hook)
    assert stored.status == "failed" and stored.attempts == 1 and "whitespace" in (stored.last_error or "")
    assert prompt.received == []
