"""Which calls the client retries, how it waits, and a push that outlives a server restart."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import pytest

from app.client import (
    NO_RETRIES,
    AsyncResonanceClient,
    ResonanceClient,
    ResonanceConnectionError,
    ResonanceError,
    RetryNotice,
    RetryPolicy,
    UnexpectedAnswer,
    normalise_url,
)
from tests.client.data import readings
from tests.factories import asset_body
from tests.processes import LiveServer

FAST = RetryPolicy(retries=3, backoff_s=0.0)
UNAVAILABLE = {"type": "about:blank", "title": "Service Unavailable", "status": 503, "detail": "restarting"}
LIST = {"items": [], "total": 0}


class Script:
    """A MockTransport handler answering from a list: a status and body, or an exception to raise."""

    def __init__(self, *steps: object) -> None:
        self.steps, self.requests = list(steps), []

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.requests.append(request)
        step = self.steps.pop(0) if len(self.steps) > 1 else self.steps[0]
        if isinstance(step, type) and issubclass(step, Exception):
            raise step("scripted failure", request=request)
        status, body = step  # type: ignore[misc]
        media = "application/problem+json" if status >= 400 else "application/json"
        return httpx.Response(status, json=body, headers={"Content-Type": media})


def _client(script: Script, retry: RetryPolicy = FAST) -> ResonanceClient:
    return ResonanceClient("http://svc", transport=httpx.MockTransport(script), retry=retry)


def _readings(n: int, ids: bool) -> list[dict]:
    return [{"component": c, "cycles": x, "value": v, **({"id": f"r{i}"} if ids else {})}
            for i, (c, x, v) in enumerate(readings(n))]


def test_reads_are_retried_on_503_and_connection_errors() -> None:
    script = Script((503, UNAVAILABLE), httpx.ConnectError, httpx.ReadError, (200, LIST))
    assert _client(script).list_assets().total == 0
    assert len(script.requests) == 4


def test_retries_run_out_with_the_last_answer_or_error() -> None:
    script = Script((503, UNAVAILABLE))
    with pytest.raises(ResonanceError) as exc:
        _client(script).list_systems()
    assert exc.value.status == 503 and len(script.requests) == 4
    script = Script(httpx.ConnectError)
    with pytest.raises(ResonanceConnectionError) as conn:
        _client(script).healthz()
    assert conn.value.attempts == 4 and len(script.requests) == 4


def test_creating_is_not_retried_once_the_request_may_have_arrived() -> None:
    for step in ((503, UNAVAILABLE), httpx.ReadError, httpx.RemoteProtocolError):
        script = Script(step, (201, {}))
        with pytest.raises((ResonanceError, ResonanceConnectionError)):
            _client(script).create_asset(asset_body())
        assert len(script.requests) == 1, step


def test_a_request_that_could_not_connect_is_retried_whatever_it_is() -> None:
    created = {"id": "s", "name": "n", "units": 1, "couplings": 0,
               "coupling": {"ahp": {"dimension_weights": {"timing": 0.5, "precision": 0.5},
                                    "state_severity": [0.1, 0.2, 0.3, 0.4],
                                    "consistency_ratio": {"dimensions": 0.0, "states": 0.0}}, "units": []}}
    script = Script(httpx.ConnectError, (201, created))
    assert _client(script).create_system({"name": "n", "units": []}).id == "s"
    assert len(script.requests) == 2


def test_measurement_posts_are_retried_only_when_every_measurement_has_an_id() -> None:
    applied = {"applied": 0, "duplicates": 3, "state": {"asset_id": "a", "components": []}}
    script = Script(httpx.ReadError, (503, UNAVAILABLE), (200, applied))
    assert _client(script).post_measurements("a", _readings(3, ids=True)).duplicates == 3
    assert len(script.requests) == 3
    for partly in (_readings(3, ids=False), _readings(2, ids=True) + _readings(3, ids=False)[2:]):
        script = Script(httpx.ReadError, (200, applied))
        with pytest.raises(ResonanceConnectionError):
            _client(script).post_measurements("a", partly)
        assert len(script.requests) == 1


def test_load_posts_are_retried_only_when_every_record_has_an_id_and_forecasts_always() -> None:
    applied = {"applied": 0, "duplicates": 2, "replayed": [], "state": {"asset_id": "a", "components": []}}
    records = [{"component": "c1", "cycles": 100.0 * k, "load": {"delta_sigma_mpa": 80.0}, "id": f"l{k}"}
               for k in (1, 2)]
    script = Script(httpx.ReadError, (503, UNAVAILABLE), (200, applied))
    assert _client(script).post_loads("a", records).duplicates == 2
    assert len(script.requests) == 3
    for partly in ([{k: v for k, v in r.items() if k != "id"} for r in records],
                   [records[0], {k: v for k, v in records[1].items() if k != "id"}]):
        script = Script(httpx.ReadError, (200, applied))
        with pytest.raises(ResonanceConnectionError):
            _client(script).post_loads("a", partly)
        assert len(script.requests) == 1
    rul = Script((503, UNAVAILABLE), httpx.ReadError, (418, {"title": "t", "status": 418}))
    with pytest.raises(ResonanceError) as exc:  # a forecast stores nothing: retried as a read
        _client(rul).post_forecast("a", [{"load": {"delta_sigma_mpa": 80.0}}])
    assert exc.value.status == 418 and len(rul.requests) == 3


def test_deletes_retractions_corrections_and_fits_are_not_retried() -> None:
    calls: list[Callable[[ResonanceClient], object]] = [
        lambda c: c.delete_asset("a"), lambda c: c.delete_system("s"),
        lambda c: c.retract_measurement("a", 1), lambda c: c.correct_measurement("a", 1, value=0.01),
        lambda c: c.fit_fleet_prior("f"), lambda c: c.delete_load("a", 1), lambda c: c.patch_load("a", 1, cycles=5.0),
    ]
    for call in calls:
        script = Script((503, UNAVAILABLE), (200, {}))
        with pytest.raises(ResonanceError):
            call(_client(script))
        assert len(script.requests) == 1


def test_no_retries_means_one_attempt() -> None:
    script = Script((503, UNAVAILABLE), (200, LIST))
    with pytest.raises(ResonanceError):
        _client(script, NO_RETRIES).list_assets()
    assert len(script.requests) == 1


def test_readyz_503_is_an_answer_not_an_outage() -> None:
    body = {"status": "not ready", "database": True, "migrations": "behind"}
    script = Script((503, body))
    assert _client(script).readyz().status == "not ready"
    assert len(script.requests) == 1


def test_backoff_doubles_up_to_its_cap_and_honours_retry_after() -> None:
    policy = RetryPolicy(retries=6, backoff_s=0.5, max_backoff_s=4.0)
    waits = [policy.delay(k) for k in range(6)]
    for k, wait in enumerate(waits):
        base = min(4.0, 0.5 * 2 ** k)
        assert base <= wait <= base * 1.25
    later = httpx.Response(503, headers={"Retry-After": "3"})
    assert 3.0 <= policy.delay(0, later) <= 3.75


def test_an_error_that_is_not_problem_json_still_raises_a_resonance_error() -> None:
    def proxy(request: httpx.Request) -> httpx.Response:
        return httpx.Response(502, text="<html>bad gateway</html>", headers={"Content-Type": "text/html"})

    with ResonanceClient("http://svc", transport=httpx.MockTransport(proxy), retry=NO_RETRIES) as c, \
            pytest.raises(ResonanceError) as exc:
        c.healthz()
    assert (exc.value.status, exc.value.title) == (502, "Bad Gateway") and "bad gateway" in exc.value.detail


def test_the_async_client_follows_the_same_rules() -> None:
    async def run(script: Script, call: Callable[[AsyncResonanceClient], object]) -> object:
        async with AsyncResonanceClient("http://svc", transport=httpx.MockTransport(script), retry=FAST) as c:
            return await call(c)  # type: ignore[misc]

    reads = Script((503, UNAVAILABLE), httpx.ConnectError, (200, LIST))
    assert asyncio.run(run(reads, lambda c: c.list_fleets())).total == 0  # type: ignore[attr-defined]
    assert len(reads.requests) == 3
    posts = Script(httpx.ReadError, (200, {}))
    with pytest.raises(ResonanceConnectionError):
        asyncio.run(run(posts, lambda c: c.post_measurements("a", _readings(2, ids=False))))
    assert len(posts.requests) == 1


@pytest.mark.slow  # starts the service as a real process
def test_a_push_survives_a_server_restart_and_stores_nothing_twice(tmp_path: Path) -> None:
    """SIGKILL the service while batches are in flight, start it again on the same port and
    database: the client's retries carry the push through, and every reading is stored once."""
    server = LiveServer(tmp_path).start()
    n, size = 3000, 100
    items = _readings(n, ids=True)
    outcome: dict[str, object] = {"applied": 0, "duplicates": 0}
    try:
        with ResonanceClient(server.url) as setup:
            aid = setup.create_asset(asset_body("restart", n_particles=200)).id

        def pusher() -> None:
            try:
                policy = RetryPolicy(retries=10, backoff_s=0.2, max_backoff_s=2.0)
                with ResonanceClient(server.url, retry=policy) as c:
                    for start in range(0, n, size):
                        answer = c.post_measurements(aid, items[start:start + size])
                        outcome["applied"] = int(outcome["applied"]) + answer.applied  # type: ignore[call-overload]
                        outcome["duplicates"] = int(outcome["duplicates"]) + answer.duplicates  # type: ignore[call-overload]
            except Exception as exc:  # noqa: BLE001 - reported below
                outcome["error"] = exc

        thread = threading.Thread(target=pusher)
        thread.start()
        with ResonanceClient(server.url) as watch:
            deadline = time.monotonic() + 60
            while watch.list_measurements(aid, limit=1).total < n // 4 and time.monotonic() < deadline:
                time.sleep(0.05)
            stored_before = watch.list_measurements(aid, limit=1).total
        assert stored_before < n, "the push finished before the restart; make it longer"
        server.kill()
        time.sleep(0.5)
        server.start()
        thread.join(timeout=120)
        assert not thread.is_alive()
        assert "error" not in outcome, outcome.get("error")
        with ResonanceClient(server.url) as check:
            stored = list(check.iter_measurements(aid))
            history = check.read_asset_history(aid, limit=1)
        assert len(stored) == n and len({m.cycles for m in stored}) == n
        assert {m.id for m in stored} == {m["id"] for m in items}
        assert history.total == n
        assert int(outcome["applied"]) + int(outcome["duplicates"]) == n  # type: ignore[call-overload]
        assert int(outcome["applied"]) <= n
    finally:
        server.stop()


def test_the_retry_callback_hears_of_each_retry_and_can_stop_them() -> None:
    notices: list[RetryNotice] = []
    script = Script(httpx.ConnectError, (503, UNAVAILABLE), (200, LIST))
    with ResonanceClient("http://svc", transport=httpx.MockTransport(script), retry=FAST,
                         on_retry=notices.append) as c:
        assert not c.answered
        assert c.list_assets().total == 0
        assert c.answered
    assert [(n.attempt, n.retries, n.method, n.path) for n in notices] == [(1, 3, "GET", "/v1/assets"),
                                                                           (2, 3, "GET", "/v1/assets")]
    assert notices[0].not_sent and not notices[0].answered and notices[0].status is None
    assert notices[1].status == 503 and notices[1].answered and not notices[1].not_sent
    assert "HTTP 503; retry 2 of 3" in notices[1].describe()
    script = Script(httpx.ConnectError)
    with ResonanceClient("http://svc", transport=httpx.MockTransport(script), retry=FAST,
                         on_retry=lambda notice: False) as c, pytest.raises(ResonanceConnectionError) as exc:
        c.healthz()
    assert exc.value.attempts == 1 and len(script.requests) == 1


def test_a_url_without_a_scheme_is_http_and_another_scheme_is_refused() -> None:
    assert normalise_url("localhost:8871") == "http://localhost:8871"
    assert normalise_url("https://svc.example/base/") == "https://svc.example/base"
    script = Script((200, {"status": "ok"}))
    with ResonanceClient("127.0.0.1:9", transport=httpx.MockTransport(script)) as c:
        assert c.base_url == "http://127.0.0.1:9" and c.healthz().status == "ok"
    assert str(script.requests[0].url) == "http://127.0.0.1:9/healthz"
    for bad in ("ftp://svc", "ws://svc:8000", "http://"):
        with pytest.raises(ValueError, match="http://"):
            ResonanceClient(bad)


def test_an_answer_that_does_not_read_as_its_model_is_an_unexpected_answer() -> None:
    script = Script((200, {"items": "not a list"}))
    with _client(script) as c, pytest.raises(UnexpectedAnswer) as exc:
        c.list_assets()
    assert exc.value.model == "AssetsPublic" and isinstance(exc.value, ValueError)
