"""Webhooks against a live server and a receiver of the test's own on loopback (docs/alerts.md):
signed, at-least-once, retried, surviving ``kill -9``, and only to allowed hosts."""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app import serve
from app.services.webhooks import verify
from tests.factories import asset_body, plate_measurements
from tests.helpers import assert_problem
from tests.processes import Served
from tests.webhook_receivers import DrippingReceiver, Receiver

pytestmark = pytest.mark.skipif(not serve.can_hand_off(), reason="no descriptor passing on this platform")

SECRET = "s3cret-for-the-test-receiver"
CRACK = {"crack_mean_m": {"at_least": 0.0101}}


def _call(served: Served, method: str, path: str, body: Any = None) -> tuple[int, Any]:
    conn = served.connect()
    try:
        conn.request(method, path, None if body is None else json.dumps(body),
                     {"Content-Type": "application/json"})
        response = conn.getresponse()
        raw = response.read()
        return response.status, (json.loads(raw) if raw else None)
    finally:
        conn.close()


def _ok(served: Served, method: str, path: str, body: Any = None, status: int = 200) -> Any:
    code, answer = _call(served, method, path, body)
    assert code == status, answer
    return answer


def _start(tmp: Path, monkeypatch: pytest.MonkeyPatch, starts: int = 1, workers: int = 1, **env: str) -> Served:
    """A server of ``workers`` on ``tmp``'s database; ``starts`` counts its start-ups in the shared log."""
    settings = {"WEBHOOK_ALLOWED_HOSTS": "127.0.0.1", "WEBHOOK_RETRY_BASE_S": "0.2",
                "WEBHOOK_TIMEOUT_S": "2", **env}
    for key, value in settings.items():
        monkeypatch.setenv(key, value)
    srv = Served(tmp, workers=workers)
    srv.wait_started(starts * workers)
    deadline = time.monotonic() + 30  # it listens just after its start-up
    while True:
        try:
            if _call(srv, "GET", "/healthz")[0] == 200:
                return srv
        except OSError:
            if time.monotonic() > deadline:
                raise
        time.sleep(0.05)


@pytest.fixture
def receiver() -> Iterator[Receiver]:
    rec = Receiver()
    yield rec
    rec.close()


@pytest.fixture
def served(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Served]:
    srv = _start(tmp_path, monkeypatch)
    try:
        yield srv
    except BaseException:
        print(srv.log.read_text()[-6000:])  # the service's side of a failure
        raise
    finally:
        srv.stop()


def _asset_with_rule(served: Served, condition: dict[str, Any] = CRACK) -> tuple[str, dict[str, Any]]:
    aid = _ok(served, "POST", "/v1/assets", asset_body(n_particles=200), 201)["id"]
    rule = _ok(served, "POST", "/v1/alert-rules", {"asset_id": aid, "component": "c1", "condition": condition}, 201)
    return aid, rule


def _deliveries(served: Served, hook: str) -> list[dict[str, Any]]:
    return _ok(served, "GET", f"/v1/webhooks/{hook}/deliveries")["items"]


@pytest.mark.slow  # starts the service as a real process
def test_a_webhook_outside_the_allow_list_is_refused(tmp_path, monkeypatch):
    srv = _start(tmp_path, monkeypatch, WEBHOOK_ALLOWED_HOSTS="hooks.example.com:8443")
    try:
        for url in ("http://127.0.0.1:9/hook", "https://hooks.example.com/hook", "ftp://hooks.example.com:8443/",
                    "https://user:pw@hooks.example.com:8443/"):
            code, problem = _call(srv, "POST", "/v1/webhooks", {"url": url, "secret": SECRET})
            assert code == 422, (url, problem)
            assert problem["errors"][0]["loc"] == ["body", "url"]
        hook = _ok(srv, "POST", "/v1/webhooks", {"url": "https://hooks.example.com:8443/x", "secret": SECRET}, 201)
        assert "secret" not in hook
        assert _ok(srv, "GET", "/v1/webhooks")["total"] == 1
        _ok(srv, "DELETE", f"/v1/webhooks/{hook['id']}", status=204)
        assert _call(srv, "GET", f"/v1/webhooks/{hook['id']}")[0] == 404
    finally:
        srv.stop()


@pytest.fixture
def hooks_client(database_url: str, monkeypatch: pytest.MonkeyPatch) -> Iterator[Any]:
    """An in-process client whose allow-list has 127.0.0.1, without a delivery thread."""
    from fastapi.testclient import TestClient

    from app.main import create_app
    from tests.helpers import clear_caches

    monkeypatch.setenv("WEBHOOK_ALLOWED_HOSTS", "127.0.0.1,[::1]")
    monkeypatch.setenv("WEBHOOK_DELIVERY", "false")
    clear_caches()
    with TestClient(create_app()) as client:
        yield client


@pytest.mark.parametrize("url", [
    "http://127.0.0.1:9/ho ok",  # a space
    "http://127.0.0.1:9/ho\r\nok",  # CR/LF, once silently stripped by the URL parser
    "http://127.0.0.1:9/hook\n",
    "http://127.0.0.1:9/\thook",
    " http://127.0.0.1:9/hook",
    "http://127.0.0.1:9/h\x00ok",
    "http://127.0.0.1:9/h\x7fok",
    "http://127.0.0.1:9/hoök",
    "http://127.0.0.1:9/a<b>",
    "http://127.0.0.1:9/a\\b",
    "http://127.0.0.1:9/%zz",
    "http://127.0.0.1:9/hook#frag",
    "http://user@127.0.0.1:9/hook",
    "http://user:pw@127.0.0.1:9/hook",
    "ftp://127.0.0.1:9/hook",
    "file:///etc/passwd",
    "javascript:alert(1)",
    "http:/127.0.0.1:9/hook",
    "http://127.0.0.1:0/hook",
    "http://127.0.0.1:65536/hook",
    "http://[::1%25lo]:9/hook",
    "http://127.0.0.1:9/" + "a" * 2000,
])
def test_a_malformed_webhook_url_is_refused_at_url_and_nothing_is_stored(hooks_client, url):
    r = hooks_client.post("/v1/webhooks", json={"url": url, "secret": SECRET})
    problem = assert_problem(r, 422, ["body", "url"])
    assert len(problem["errors"]) == 1
    assert hooks_client.get("/v1/webhooks").json()["total"] == 0


def test_a_well_formed_webhook_url_is_stored_exactly_as_given(hooks_client):
    for url in ("http://127.0.0.1:9/hook?tenant=a&x=%2F", "HTTP://127.0.0.1:9/", "http://[::1]:9/h"):
        r = hooks_client.post("/v1/webhooks", json={"url": url, "secret": SECRET})
        assert r.status_code == 201, r.text
        assert r.json()["url"] == url
    assert hooks_client.get("/v1/webhooks").json()["total"] == 3


@pytest.mark.slow  # starts the service as a real process
def test_an_empty_allow_list_refuses_every_webhook(tmp_path, monkeypatch):
    srv = _start(tmp_path, monkeypatch, WEBHOOK_ALLOWED_HOSTS="")
    try:
        code, problem = _call(srv, "POST", "/v1/webhooks", {"url": "http://127.0.0.1:9/hook", "secret": SECRET})
        assert code == 422 and "WEBHOOK_ALLOWED_HOSTS" in problem["errors"][0]["msg"]
    finally:
        srv.stop()


def test_the_event_reaches_the_receiver_signed_once_and_the_clear_follows(served, receiver):
    hook = _ok(served, "POST", "/v1/webhooks", {"url": receiver.url, "secret": SECRET}, 201)
    aid, rule = _asset_with_rule(served)
    _ok(served, "POST", f"/v1/assets/{aid}/measurements", {"measurements": plate_measurements(3)})
    events = _ok(served, "GET", "/v1/events")["items"]
    assert [e["type"] for e in events] == ["raised"]
    (post,) = receiver.wait_for(1)
    assert verify(SECRET, post["headers"]["X-Resonance-Signature"], post["body"])
    assert not verify("another-secret-entirely", post["headers"]["X-Resonance-Signature"], post["body"])
    payload = json.loads(post["body"])
    assert payload["id"] == events[0]["id"] == post["headers"]["X-Resonance-Event-Id"]
    assert payload["event"]["rule"] == rule["id"] and payload["event"]["asset"] == aid
    assert payload["webhook"] == hook["id"] and payload["type"] == "raised"
    deadline = time.monotonic() + 10
    while _deliveries(served, hook["id"])[0]["status"] != "delivered" and time.monotonic() < deadline:
        time.sleep(0.1)
    (log,) = _deliveries(served, hook["id"])
    assert log["status"] == "delivered" and log["attempts"] == 1 and log["last_status"] == 204

    _ok(served, "PATCH", f"/v1/alert-rules/{rule['id']}", {"condition": {"crack_mean_m": {"at_least": 0.5}}})
    _ok(served, "POST", f"/v1/assets/{aid}/measurements", {"measurements": plate_measurements(4)[3:]})
    posts = receiver.wait_for(2)
    assert [json.loads(p["body"])["type"] for p in posts] == ["raised", "cleared"]
    time.sleep(1.0)
    assert len(receiver.received) == 2  # nothing twice


def test_a_receiver_that_fails_three_times_still_gets_the_event_once(served):
    receiver = Receiver(fail=3)
    try:
        hook = _ok(served, "POST", "/v1/webhooks", {"url": receiver.url, "secret": SECRET, "events": ["raised"]},
                   201)
        aid, _ = _asset_with_rule(served)
        _ok(served, "POST", f"/v1/assets/{aid}/measurements", {"measurements": plate_measurements(2)})
        posts = receiver.wait_for(4)
        assert len({p["headers"]["X-Resonance-Event-Id"] for p in posts}) == 1
        assert all(verify(SECRET, p["headers"]["X-Resonance-Signature"], p["body"]) for p in posts)
        deadline = time.monotonic() + 10
        while _deliveries(served, hook["id"])[0]["status"] != "delivered" and time.monotonic() < deadline:
            time.sleep(0.1)
        (log,) = _deliveries(served, hook["id"])
        assert log["status"] == "delivered" and log["attempts"] == 4
        time.sleep(1.0)
        assert len(receiver.received) == 4  # delivered once; the three before it were refused
    finally:
        receiver.close()


@pytest.mark.slow  # starts the service as a real process
def test_an_event_written_before_kill_9_is_delivered_after_the_restart(tmp_path, monkeypatch, receiver):
    srv = _start(tmp_path, monkeypatch, WEBHOOK_DELIVERY="false")  # nothing leaves before the kill
    try:
        _ok(srv, "POST", "/v1/webhooks", {"url": receiver.url, "secret": SECRET}, 201)
        aid, _ = _asset_with_rule(srv)
        _ok(srv, "POST", f"/v1/assets/{aid}/measurements", {"measurements": plate_measurements(2)})
        (event,) = _ok(srv, "GET", "/v1/events")["items"]
        os.killpg(srv.proc.pid, signal.SIGKILL)
        srv.proc.wait(timeout=10)
    finally:
        srv.stop()
    assert receiver.received == []
    again = _start(tmp_path, monkeypatch, starts=2, WEBHOOK_DELIVERY="true")
    try:
        (post,) = receiver.wait_for(1)
        assert json.loads(post["body"])["id"] == event["id"]
        assert verify(SECRET, post["headers"]["X-Resonance-Signature"], post["body"])
        assert [e["id"] for e in _ok(again, "GET", "/v1/events")["items"]] == [event["id"]]
    finally:
        again.stop()


def test_a_slow_receiver_does_not_slow_ingestion(served):
    """A receiver that never answers in time: measurements are acknowledged as fast as without one."""
    import socket

    hang = socket.socket()
    hang.bind(("127.0.0.1", 0))
    hang.listen(16)  # accepts connections, never answers
    try:
        url = f"http://127.0.0.1:{hang.getsockname()[1]}/hook"
        _ok(served, "POST", "/v1/webhooks", {"url": url, "secret": SECRET}, 201)
        aid, _ = _asset_with_rule(served, {"engine_event": "degenerate"})
        rule_all = _ok(served, "POST", "/v1/alert-rules", {"asset_id": aid, "condition": CRACK}, 201)
        assert rule_all["asset_id"] == aid
        start = time.monotonic()
        for m in plate_measurements(10):
            _ok(served, "POST", f"/v1/assets/{aid}/measurements", {"measurements": [m]})
        assert time.monotonic() - start < 5.0  # the delivery timeout is 2 s per try
    finally:
        hang.close()


@pytest.mark.slow  # starts the service as a real process
def test_two_workers_and_a_dripping_receiver_one_post_one_recorded_try_and_the_other_delivery_goes_through(
        tmp_path, monkeypatch, receiver):
    """A receiver that drips its answer a byte every 0.5 s, on a two-worker server: its post ends at
    the 1 s deadline and is recorded as one failed try with a retry scheduled (none within the
    test), neither worker posts it again meanwhile, and another webhook's event is delivered."""
    dripping = DrippingReceiver(interval=0.5)
    srv = _start(tmp_path, monkeypatch, workers=2, WEBHOOK_TIMEOUT_S="1", WEBHOOK_RETRY_BASE_S="60")
    try:
        slow = _ok(srv, "POST", "/v1/webhooks", {"url": dripping.url, "secret": SECRET}, 201)["id"]
        fast = _ok(srv, "POST", "/v1/webhooks", {"url": receiver.url, "secret": SECRET}, 201)["id"]
        aid, _ = _asset_with_rule(srv)
        _ok(srv, "POST", f"/v1/assets/{aid}/measurements", {"measurements": plate_measurements(2)})
        receiver.wait_for(1)
        deadline = time.monotonic() + 15
        while _deliveries(srv, slow)[0]["attempts"] == 0 and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(1.5)  # both workers keep polling: nothing may claim the row again
        (log,) = _deliveries(srv, slow)
        assert log["status"] == "pending" and log["attempts"] == 1 and log["last_status"] is None
        assert "deadline" in log["last_error"] and log["next_attempt_at"] > log["last_attempt_at"]
        assert dripping.connections == 1 and dripping.most_open == 1
        assert _deliveries(srv, fast)[0]["status"] == "delivered" and len(receiver.received) == 1
    finally:
        srv.stop()
        dripping.close()


def test_two_delivery_workers_never_claim_the_same_row(database_url, monkeypatch):
    """Each worker claims in one transaction the oldest due row of each webhook with no post in
    flight: what one holds, the other cannot take, and a webhook has one row claimed at most."""
    from fastapi.testclient import TestClient

    from app.main import create_app
    from tests.helpers import clear_caches

    monkeypatch.setenv("WEBHOOK_DELIVERY", "false")  # the two workers below are the only ones
    clear_caches()
    with TestClient(create_app()) as client:
        _two_workers(client)


def _two_workers(client) -> None:
    from sqlalchemy import select

    from app.db.models import Webhook, WebhookDelivery, utcnow
    from app.db.session import get_sessionmaker
    from app.services.alert_rules import bump_generation
    from app.services.webhooks import DeliveryWorker

    factory = get_sessionmaker()
    client.post("/v1/alert-rules", json={"condition": CRACK})
    with factory() as session:  # two webhook rows as the allow-list would have admitted them
        for hook in ("w1", "w2"):
            session.add(Webhook(id=hook, tenant="default", url=f"http://127.0.0.1:9/{hook}", secret=SECRET,
                                events=["raised", "cleared"], created_at=utcnow()))
        bump_generation(session, "default")
        session.commit()
    for name in ("a", "b"):  # two raised events, each with a row per webhook
        aid = client.post("/v1/assets", json=asset_body(name=name, n_particles=200)).json()["id"]
        client.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(2)})
    with factory() as session:
        rows = session.execute(select(WebhookDelivery.id, WebhookDelivery.webhook_id)
                               .order_by(WebhookDelivery.id)).all()
    assert len(rows) == 4
    oldest = {hook: min(i for i, h in rows if h == hook) for hook in ("w1", "w2")}
    first, second = DeliveryWorker(factory), DeliveryWorker(factory)
    results: dict[str, list[int]] = {}
    start = threading.Barrier(2)

    def claim(key: str, worker: DeliveryWorker) -> None:
        start.wait()
        results[key] = [r.id for r in worker._claim()]

    threads = [threading.Thread(target=claim, args=(k, w)) for k, w in (("a", first), ("b", second))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    claimed = results["a"] + results["b"]
    assert sorted(claimed) == sorted(oldest.values())  # one row per webhook, its oldest, claimed once
    assert first._claim() == [] and second._claim() == []  # held until recorded or their lease ends
