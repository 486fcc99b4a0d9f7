"""The operator's commands against a mocked service: alerts, the event feed, webhooks, retracting and
correcting a measurement, and an asset's history. (Against a live service: tests/client/test_cli_live.py.)"""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.cli import main


class Service:
    """A MockTransport handler: ``routes`` maps (method, path) to a body or a function of the request."""

    def __init__(self, routes: dict[tuple[str, str], Any]) -> None:
        self.routes, self.requests = routes, []

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.requests.append(request)
        answer = self.routes.get((request.method, request.url.path))
        if answer is None:
            return httpx.Response(404, json={"title": "Not Found", "status": 404, "detail": "no such route"},
                                  headers={"Content-Type": "application/problem+json"})
        if callable(answer):
            answer = answer(request)
        if isinstance(answer, httpx.Response):
            return answer
        return httpx.Response(200, json=answer)


def run(argv: list[str], service: Service) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(argv, transport=httpx.MockTransport(service), stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def event(n: int, kind: str = "raised", asset: str = "a1", acknowledged: dict | None = None) -> dict[str, Any]:
    return {"id": f"ev-{n:04d}-aaaa", "position": n, "type": kind, "rule": "rule-1", "asset": asset,
            "component": "rotor", "seq": n, "cycles": 1000.0 * n,
            "values": {"failure_probability": 0.12, "horizon_cycles": 5000.0, "at_least": 0.1, "hysteresis": 0.1},
            "time": "2026-12-18T10:55:14Z", "superseded_at": None, "acknowledged": acknowledged}


def open_alert(n: int, asset: str = "a1", acknowledged: dict | None = None) -> dict[str, Any]:
    return {"rule": "rule-1", "asset": asset, "component": "rotor",
            "since": event(n, asset=asset, acknowledged=acknowledged)}


class AlertService(Service):
    """Open alerts that the service acknowledges as POST /v1/alerts/{id}/ack does (the first stands)."""

    def __init__(self, *alerts: dict[str, Any]) -> None:
        self.alerts = {a["since"]["id"]: a for a in alerts}
        super().__init__({("GET", "/v1/alerts"): self._list})
        for alert_id in self.alerts:
            self.routes[("POST", f"/v1/alerts/{alert_id}/ack")] = self._ack

    def _list(self, request: httpx.Request) -> dict[str, Any]:
        asset = request.url.params.get("asset")
        items = [a for a in self.alerts.values() if asset is None or a["asset"] == asset]
        return {"items": items, "total": len(items)}

    def _ack(self, request: httpx.Request) -> dict[str, Any]:
        alert = self.alerts[request.url.path.split("/")[3]]
        body = json.loads(request.content) if request.content else {}
        if alert["since"]["acknowledged"] is None:
            alert["since"]["acknowledged"] = {"at": "2026-12-24T12:00:00Z", "by": "key-0123456789ab",
                                              "note": body.get("note")}
        return alert

    def acks(self) -> list[httpx.Request]:
        return [r for r in self.requests if r.method == "POST"]


# --- alerts ------------------------------------------------------------------------------------

def test_alerts_list_shows_the_open_alerts_with_their_values_and_acknowledgements() -> None:
    ack = {"at": "2026-12-24T12:00:00Z", "by": "key-0123456789ab", "note": "crew informed"}
    service = AlertService(open_alert(1), open_alert(2, "a2", acknowledged=ack))
    code, out, err = run(["alerts", "list"], service)
    assert (code, err) == (0, "")
    assert "open alerts (2)" in out
    row = next(line for line in out.splitlines() if "ev-0001-aaaa" in line)
    assert "a1" in row and "rotor" in row and "failure_probability 0.12 (horizon_cycles 5,000, at_least 0.1)" in row
    assert "key-0123456789ab" in next(line for line in out.splitlines() if "ev-0002-aaaa" in line)
    code, out, _ = run(["alerts", "list", "--asset", "a2", "--json"], service)
    assert service.requests[-1].url.params["asset"] == "a2"
    assert [a["since"]["id"] for a in json.loads(out)] == ["ev-0002-aaaa"]
    code, out, _ = run(["alerts", "list", "--unacked"], service)
    assert "ev-0001-aaaa" in out and "ev-0002-aaaa" not in out


def test_alerts_ack_asks_the_service_and_says_who_acknowledged() -> None:
    service = AlertService(open_alert(1), open_alert(2))
    code, out, err = run(["alerts", "ack", "ev-0001", "--note", "crew informed"], service)
    assert (code, err) == (0, "")
    assert out.startswith("acknowledged ev-0001-aaaa (a1 / rotor, rule rule-1)") and "key-0123456789ab" in out
    (posted,) = service.acks()
    assert posted.url.path == "/v1/alerts/ev-0001-aaaa/ack" and json.loads(posted.content) == {"note": "crew informed"}
    code, out, _ = run(["alerts", "list", "--unacked"], service)
    assert "ev-0002-aaaa" in out and "ev-0001-aaaa" not in out


def test_alerts_ack_all_acknowledges_only_what_no_one_has(monkeypatch: pytest.MonkeyPatch) -> None:
    ack = {"at": "2026-12-24T11:00:00Z", "by": "key-aaaaaaaaaaaa", "note": None}
    service = AlertService(open_alert(1, acknowledged=ack), open_alert(2), open_alert(3, "a2"))
    code, out, _ = run(["alerts", "ack", "--all", "--asset", "a1"], service)
    assert code == 0 and [r.url.path for r in service.acks()] == ["/v1/alerts/ev-0002-aaaa/ack"]
    assert service.acks()[0].content == b""  # no note: no body
    code, out, _ = run(["alerts", "ack", "--all", "--json"], service)
    assert [a["since"]["id"] for a in json.loads(out)] == ["ev-0003-aaaa"]


def test_alerts_ack_of_an_unknown_or_ambiguous_alert_acknowledges_nothing() -> None:
    service = AlertService(open_alert(1), open_alert(2))
    code, out, err = run(["alerts", "ack", "ev-9"], service)
    assert (code, out) == (3, "") and "no open alert has an id starting 'ev-9'" in err
    code, _, err = run(["alerts", "ack", "ev-000"], service)
    assert code == 3 and "more than one open alert" in err
    for argv in (["alerts", "ack"], ["alerts", "ack", "ev-0001", "--all"], ["alerts", "ack", "ev-1", "--asset", "a"],
                 ["alerts", "ack", "ev-0001", "--note", "x" * 501]):
        assert run(argv, service)[0] == 2, argv
    assert service.acks() == []


# --- events follow -------------------------------------------------------------------------------

class Feed:
    """GET /v1/events as the service answers it: pages by position, each naming ``next`` and ``more``."""

    def __init__(self, n: int) -> None:
        self.events = [event(k, "raised" if k % 2 else "cleared") for k in range(1, n + 1)]
        self.afters: list[str | None] = []

    def __call__(self, request: httpx.Request) -> dict[str, Any]:
        after, limit = request.url.params.get("after"), int(request.url.params["limit"])
        self.afters.append(after)
        rows = [e for e in self.events if e["seq"] > int(after or 0)]
        if request.url.params.get("type"):
            rows = [e for e in rows if e["type"] == request.url.params["type"]]
        page, more = rows[:limit], len(rows) > limit
        return {"items": page, "next": str(page[-1]["position"]) if page else (after or "0"), "more": more}


def test_events_follow_once_prints_the_whole_feed_in_order(tmp_path: Path) -> None:
    feed = Feed(5)
    code, out, err = run(["events", "follow", "--once", "--limit", "2"], Service({("GET", "/v1/events"): feed}))
    assert (code, err) == (0, "")
    lines = out.splitlines()
    assert [line.split()[1] for line in lines] == ["raised", "cleared", "raised", "cleared", "raised"]
    assert "a1 / rotor  rule rule-1  seq 1  cycles 1,000  failure_probability 0.12" in lines[0]
    assert feed.afters == [None, "2", "4", "5"]  # the last poll finds nothing new


def test_events_follow_resumes_from_its_cursor_file_printing_each_event_once(tmp_path: Path) -> None:
    cursor = tmp_path / "cursor.json"
    feed = Feed(3)
    service = Service({("GET", "/v1/events"): feed})
    argv = ["events", "follow", "--once", "--json", "--limit", "2", "--cursor-file", str(cursor)]
    code, out, _ = run(argv, service)
    assert code == 0 and [json.loads(line)["seq"] for line in out.splitlines()] == [1, 2, 3]
    assert json.loads(cursor.read_text()) == {"after": "3"}
    code, out, _ = run(argv, service)
    assert (code, out) == (0, "")  # nothing new: nothing printed twice
    feed.events += [event(4), event(5, "cleared")]
    code, out, _ = run(argv, service)
    assert [json.loads(line)["seq"] for line in out.splitlines()] == [4, 5]
    assert json.loads(cursor.read_text())["after"] == "5"


def test_events_follow_since_a_cursor_or_now_and_with_filters() -> None:
    feed = Feed(6)
    service = Service({("GET", "/v1/events"): feed})
    code, out, _ = run(["events", "follow", "--once", "--since", "4", "--json"], service)
    assert [json.loads(line)["seq"] for line in out.splitlines()] == [5, 6] and feed.afters[-2:] == ["4", "6"]
    code, out, _ = run(["events", "follow", "--once", "--since", "now", "--limit", "2"], service)
    assert (code, out) == (0, "")
    code, out, _ = run(["events", "follow", "--once", "--type", "cleared", "--asset", "a1", "--json"], service)
    assert [json.loads(line)["seq"] for line in out.splitlines()] == [2, 4, 6]
    assert service.requests[-1].url.params["asset"] == "a1"


def test_events_follow_waits_for_new_events_and_says_how_to_resume(monkeypatch: pytest.MonkeyPatch) -> None:
    feed = Feed(1)
    sleeps: list[float] = []

    def sleep(seconds: float) -> None:
        sleeps.append(seconds)
        if len(sleeps) == 1:
            feed.events.append(event(2, "cleared"))
        else:
            raise KeyboardInterrupt

    monkeypatch.setattr("app.cli.events.time.sleep", sleep)
    code, out, err = run(["events", "follow", "--interval", "0.5"], Service({("GET", "/v1/events"): feed}))
    assert code == 130 and [line.split()[1] for line in out.splitlines()] == ["raised", "cleared"]
    assert sleeps == [0.5, 0.5] and "stopped; resume with --since 2" in err


def test_events_follow_rides_out_an_outage_once_it_has_read_the_feed(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("app.client.RetryPolicy.delay", lambda self, attempt, response=None: 0.0)
    feed = Feed(3)
    answers: list[Callable[[httpx.Request], Any]] = [feed, feed, lambda r: httpx.Response(
        503, json={"title": "Service Unavailable", "status": 503, "detail": "restarting"})] + [feed] * 3
    waits: list[float] = []

    def sleep(seconds: float) -> None:
        waits.append(seconds)
        if len(waits) > 2:
            raise KeyboardInterrupt

    monkeypatch.setattr("app.cli.events.time.sleep", sleep)
    code, out, err = run(["events", "follow", "--limit", "2", "--retries", "0"],
                         Service({("GET", "/v1/events"): lambda r: answers.pop(0)(r)}))
    assert code == 130 and len(out.splitlines()) == 3
    assert "503 Service Unavailable: restarting; polling again in 4 s" in err
    assert "stopped; resume with --since 3 (or keep the cursor with --cursor-file)" in err


def test_events_follow_refuses_bad_settings_before_sending(tmp_path: Path) -> None:
    service = Service({})
    assert run(["events", "follow", "--interval", "-1"], service)[0] == 2
    bad = tmp_path / "cursor.json"
    bad.write_text('{"after": 7}')
    code, _, err = run(["events", "follow", "--cursor-file", str(bad)], service)
    assert code == 2 and "not a feed cursor" in err and service.requests == []


# --- webhooks ------------------------------------------------------------------------------------

WEBHOOK = {"id": "hook-1", "url": "http://127.0.0.1:9000/hook", "events": ["raised", "cleared"],
           "created_at": "2026-12-18T10:00:00Z"}


def test_webhooks_add_makes_a_secret_and_prints_it_once() -> None:
    service = Service({("POST", "/v1/webhooks"): lambda r: httpx.Response(201, json=WEBHOOK)})
    code, out, err = run(["webhooks", "add", "http://127.0.0.1:9000/hook", "--url", "http://svc:8000"], service)
    assert (code, err) == (0, "") and str(service.requests[0].url) == "http://svc:8000/v1/webhooks"
    sent = json.loads(service.requests[0].content)
    assert sent["url"] == "http://127.0.0.1:9000/hook" and sent["events"] == ["raised", "cleared"]
    assert len(sent["secret"]) >= 16 and f"X-Resonance-Signature with it): {sent['secret']}" in out


def test_webhooks_add_reads_its_secret_from_a_file_and_checks_the_event_types(tmp_path: Path) -> None:
    secret = tmp_path / "secret"
    secret.write_text("a-shared-secret-of-some-length\n")
    hook = {**WEBHOOK, "events": ["raised"]}
    service = Service({("POST", "/v1/webhooks"): lambda r: httpx.Response(201, json=hook)})
    code, out, _ = run(["webhooks", "add", WEBHOOK["url"], "--secret-file", str(secret), "--events", "raised",
                        "--json"], service)
    assert code == 0 and "secret" not in json.loads(out)
    sent = json.loads(service.requests[0].content)
    assert sent == {"url": WEBHOOK["url"], "secret": "a-shared-secret-of-some-length", "events": ["raised"]}
    assert run(["webhooks", "add", WEBHOOK["url"], "--events", "fired"], Service({}))[0] == 2
    refused = Service({("POST", "/v1/webhooks"): lambda r: httpx.Response(
        422, json={"title": "Unprocessable Content", "status": 422, "detail": "host not in WEBHOOK_ALLOWED_HOSTS",
                   "errors": [{"loc": ["body", "url"], "msg": "host not allowed"}]})})
    code, _, err = run(["webhooks", "add", "http://elsewhere/hook"], refused)
    assert code == 3 and "body.url: host not allowed" in err


def test_webhooks_list_and_deliveries() -> None:
    delivery = {"id": 3, "event_id": "ev-0001-aaaa", "status": "failed", "attempts": 8,
                "created_at": "2026-12-18T10:00:00Z", "next_attempt_at": None,
                "last_attempt_at": "2026-12-18T11:00:00Z", "last_status": 500, "last_error": "HTTP 500",
                "delivered_at": None}
    service = Service({("GET", "/v1/webhooks"): {"items": [WEBHOOK], "total": 1},
                       ("GET", "/v1/webhooks/hook-1/deliveries"): {"items": [delivery], "total": 1}})
    code, out, _ = run(["webhooks", "list"], service)
    assert code == 0 and "hook-1" in out and "raised, cleared" in out
    code, out, _ = run(["webhooks", "deliveries", "hook-1", "--limit", "10"], service)
    row = next(line for line in out.splitlines() if "ev-0001-aaaa" in line)
    assert "failed" in row and "8" in row and "HTTP 500" in row
    assert service.requests[-1].url.params["limit"] == "10"
    code, _, err = run(["webhooks", "deliveries", "nope"], service)
    assert code == 3 and "no such route" in err


# --- measurements retract | correct, history ------------------------------------------------------

def _changed(action: str, value: float) -> dict[str, Any]:
    summary = {"mean": 0.0123, "sd": 0.0004, "q025": 0.0115, "q50": 0.0123, "q975": 0.0131}
    return {"measurement": {"seq": 5, "component": "c1", "cycles": 5000.0, "value": value,
                            "received_at": "2026-12-18T10:00:00Z", "treatment": "normal",
                            "retracted_at": "2026-12-18T11:00:00Z" if action == "retract" else None},
            "change": {"id": 1, "component": "c1", "seq": 5, "action": action,
                       "before": {"value": 0.0239, "treatment": "forced"},
                       "after": None if action == "retract" else {"value": value, "treatment": "normal"},
                       "key_name": "default", "changed_at": "2026-12-18T11:00:00Z"},
            "state": {"id": "c1", "cycles": 4000.0, "n_particles": 200, "crack_m": summary, "log10_c": summary,
                      "m": summary, "margin_m": summary, "disturbance": {"u": 0.0}, "ess": 180.0,
                      "outside_validity": False}}


def test_measurements_retract_and_correct() -> None:
    service = Service({("DELETE", "/v1/assets/A/measurements/5"): _changed("retract", 0.0239),
                       ("PATCH", "/v1/assets/A/measurements/5"): _changed("correct", 0.0139)})
    code, out, err = run(["measurements", "retract", "A", "5"], service)
    assert (code, err) == (0, "")
    assert out.splitlines() == ["retracted measurement 5 of c1 at cycles 5,000",
                                "c1 rebuilt: cycles 4,000, crack 0.0123 m (sd 0.0004)"]
    code, out, _ = run(["measurements", "correct", "A", "5", "--value", "0.0139"], service)
    assert code == 0 and out.splitlines()[0] == "corrected measurement 5 of c1 at cycles 5,000: value 0.0239 → 0.0139"
    assert json.loads(service.requests[-1].content) == {"value": 0.0139}
    run(["measurements", "correct", "A", "5", "--sigma-m", "0.002", "--force"], service)
    assert json.loads(service.requests[-1].content) == {"sigma_m": 0.002, "force": True}
    before = len(service.requests)
    code, _, err = run(["measurements", "correct", "A", "5"], service)
    assert code == 2 and "give --value, --sigma-m or both" in err and len(service.requests) == before
    with pytest.raises(SystemExit) as exc:
        main(["measurements", "retract", "A", "five"])
    assert exc.value.code == 2


def test_history_shows_the_posterior_after_each_measurement() -> None:
    summary = {"mean": 0.0123, "sd": 0.0004, "q025": 0.0115, "q50": 0.0123, "q975": 0.0131}
    item = {"component": "c1", "seq": 3, "cycles": 3000.0, "crack_m": summary, "log10_c": summary, "m": summary,
            "disturbance": {"u": 0.0}, "ess": 150.0, "treatment": "robust", "degenerate": True}
    service = Service({("GET", "/v1/assets/A/history"): {"items": [item], "total": 1}})
    code, out, _ = run(["history", "A", "--component", "c1"], service)
    assert code == 0 and "history of A (rows 1–1 of 1)" in out
    row = next(line for line in out.splitlines() if "3,000" in line)
    assert "robust, degenerate" in row and "0.0123" in row
    assert service.requests[0].url.params["component"] == "c1"
    assert run(["history", "A", "--last", "0"], service)[0] == 2


def test_help_lists_the_operator_commands(capsys: pytest.CaptureFixture[str]) -> None:
    for argv, words in ((["--help"], ("alerts", "events", "webhooks", "history")),
                        (["alerts", "--help"], ("list", "ack")), (["events", "--help"], ("follow",)),
                        (["webhooks", "--help"], ("add", "list", "deliveries")),
                        (["measurements", "--help"], ("push", "list", "retract", "correct"))):
        with pytest.raises(SystemExit):
            main(argv)
        text = capsys.readouterr().out
        assert all(word in text for word in words), (argv, text)
