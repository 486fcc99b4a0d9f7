"""Alert rules, the event feed, open alerts and webhooks through the client (sync and async) and the
operator's commands, against a live service that allows webhooks to loopback."""

from __future__ import annotations

import asyncio
import io
import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.cli import main
from app.client import AsyncResonanceClient, FeedCursor, ResonanceClient, ResonanceError, RetryPolicy
from app.client.models import (
    AlertEventsPublic,
    AlertRulePublic,
    AlertRulesPublic,
    OpenAlert,
    WebhookDeliveriesPublic,
    WebhookPublic,
    WebhooksPublic,
)
from tests.factories import asset_body, plate_measurements
from tests.helpers import free_port
from tests.processes import LiveServer

#: a crack mean every plate reading exceeds (they start at 0.01 m): raised by the first measurement
RULE = {"condition": {"crack_mean_m": {"at_least": 0.005}}}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    srv = LiveServer(tmp_path_factory.mktemp("operator"))
    srv.env |= {"WEBHOOK_ALLOWED_HOSTS": "127.0.0.1", "WEBHOOK_RETRY_BASE_S": "60"}
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture
def client(server: LiveServer) -> Iterator[ResonanceClient]:
    with ResonanceClient(server.url, retry=RetryPolicy(retries=2, backoff_s=0.05)) as c:
        yield c


def run(server: LiveServer, *argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main([*argv, "--url", server.url], stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def _raised(client: ResonanceClient, name: str) -> tuple[str, AlertRulePublic]:
    aid = client.create_asset(asset_body(name, n_particles=200)).id
    rule = client.create_alert_rule({**RULE, "asset_id": aid})
    client.post_measurements(aid, plate_measurements(3))
    return aid, rule


def test_alert_rules_events_and_open_alerts_through_the_client(client: ResonanceClient) -> None:
    aid, rule = _raised(client, "client-alerts")
    assert isinstance(rule, AlertRulePublic) and rule.asset_id == aid and rule.hysteresis == 0.1
    assert client.read_alert_rule(rule.id) == rule
    listed = client.list_alert_rules(limit=1000)
    assert isinstance(listed, AlertRulesPublic) and rule.id in {r.id for r in listed.items}
    changed = client.change_alert_rule(rule.id, {"hysteresis": 0.2})
    assert changed.hysteresis == 0.2 and changed.condition == rule.condition
    page = client.list_alert_events(asset=aid)
    assert isinstance(page, AlertEventsPublic) and [e.type for e in page.items] == ["raised"]
    cursor, events = client.poll_events(FeedCursor(), asset=aid)
    assert [e.id for e in events] == [page.items[0].id]
    again, events = client.poll_events(cursor, asset=aid)
    assert list(events) == [] and again.after == cursor.after
    (alert,) = client.list_open_alerts(aid).items
    assert isinstance(alert, OpenAlert) and alert.rule == rule.id and alert.since.id == page.items[0].id
    acked = client.acknowledge_alert(alert.since.id, "seen")
    assert acked.since.acknowledged is not None and acked.since.acknowledged.note == "seen"
    assert client.acknowledge_alert(alert.since.id).since.acknowledged == acked.since.acknowledged
    client.delete_alert_rule(rule.id)
    assert client.list_open_alerts(aid).items == []
    with pytest.raises(ResonanceError) as exc:
        client.acknowledge_alert(alert.since.id)
    assert exc.value.status == 409
    with pytest.raises(ResonanceError) as exc:
        client.read_alert_rule(rule.id)
    assert exc.value.status == 404
    with pytest.raises(ResonanceError) as exc:
        client.create_alert_rule({"condition": {}})
    assert exc.value.status == 422


def test_webhooks_through_the_client(client: ResonanceClient) -> None:
    hook = client.create_webhook({"url": f"http://127.0.0.1:{free_port()}/hook", "secret": "s" * 32,
                                  "events": ["raised"]})
    assert isinstance(hook, WebhookPublic) and hook.events == ["raised"]
    assert client.read_webhook(hook.id) == hook
    listed = client.list_webhooks()
    assert isinstance(listed, WebhooksPublic) and hook.id in {h.id for h in listed.items}
    deliveries = client.list_webhook_deliveries(hook.id)
    assert isinstance(deliveries, WebhookDeliveriesPublic)
    client.delete_webhook(hook.id)
    with pytest.raises(ResonanceError) as exc:
        client.list_webhook_deliveries(hook.id)
    assert exc.value.status == 404
    with pytest.raises(ResonanceError) as exc:
        client.create_webhook({"url": "http://elsewhere.example/hook", "secret": "s" * 32})
    assert exc.value.status == 422


def test_the_async_client_covers_alerts_and_webhooks(server: LiveServer, client: ResonanceClient) -> None:
    aid, rule = _raised(client, "async-alerts")

    async def scenario() -> dict[str, object]:
        async with AsyncResonanceClient(server.url) as c:
            hook = await c.create_webhook({"url": f"http://127.0.0.1:{free_port()}/h", "secret": "t" * 20})
            out: dict[str, object] = {
                "rules": await c.list_alert_rules(), "rule": await c.read_alert_rule(rule.id),
                "changed": await c.change_alert_rule(rule.id, {"hysteresis": 0.3}),
                "events": await c.list_alert_events(asset=aid), "open": await c.list_open_alerts(aid),
                "polled": await c.poll_events(None, asset=aid), "hooks": await c.list_webhooks(),
                "hook": await c.read_webhook(hook.id), "deliveries": await c.list_webhook_deliveries(hook.id)}
            await c.delete_webhook(hook.id)
            out["acked"] = await c.acknowledge_alert(out["open"].items[0].since.id)  # type: ignore[attr-defined]
            await c.delete_alert_rule(rule.id)
            out["after"] = await c.list_open_alerts(aid)
            return out

    out = asyncio.run(scenario())
    assert isinstance(out["rules"], AlertRulesPublic) and out["rule"] == rule
    assert out["changed"].hysteresis == 0.3  # type: ignore[attr-defined]
    assert [e.type for e in out["events"].items] == ["raised"]  # type: ignore[attr-defined]
    assert out["open"].total == 1 and len(out["polled"][1]) == 1  # type: ignore[attr-defined,index]
    assert out["acked"].since.acknowledged is not None  # type: ignore[attr-defined]
    assert isinstance(out["deliveries"], WebhookDeliveriesPublic) and out["after"].items == []  # type: ignore


def test_the_operator_commands(server: LiveServer, client: ResonanceClient, tmp_path: Path) -> None:
    aid, rule = _raised(client, "cli-alerts")
    code, out, err = run(server, "alerts", "list", "--asset", aid)
    assert (code, err) == (0, "") and "open alerts (1)" in out and "crack_mean_m" in out
    (alert,) = client.list_open_alerts(aid).items
    code, out, _ = run(server, "alerts", "ack", alert.since.id[:12], "--note", "crew informed")
    assert code == 0 and out.startswith(f"acknowledged {alert.since.id}")
    code, out, _ = run(server, "alerts", "list", "--asset", aid, "--unacked")
    assert code == 0 and "open alerts (0)" in out
    assert client.list_open_alerts(aid).items[0].since.acknowledged.note == "crew informed"  # type: ignore

    cursor = tmp_path / "cursor.json"
    follow = ["events", "follow", "--once", "--json", "--asset", aid, "--cursor-file", str(cursor)]
    code, out, _ = run(server, *follow)
    assert code == 0 and [json.loads(line)["type"] for line in out.splitlines()] == ["raised"]
    assert run(server, *follow)[1] == ""  # resumed from the cursor file: nothing twice

    code, out, _ = run(server, "history", aid, "--last", "2")
    assert code == 0 and "rows 2–3 of 3" in out
    seq = client.list_measurements(aid).items[-1].seq
    code, out, err = run(server, "measurements", "correct", aid, str(seq), "--sigma-m", "0.002")
    assert code == 0 and out.startswith(f"corrected measurement {seq} of c1"), err
    code, out, _ = run(server, "measurements", "retract", aid, str(seq))
    assert code == 0 and out.startswith(f"retracted measurement {seq} of c1")
    code, _, err = run(server, "measurements", "retract", aid, str(seq))
    assert code == 3 and "409" in err

    code, out, _ = run(server, "webhooks", "add", f"http://127.0.0.1:{free_port()}/hook", "--json")
    assert code == 0
    hook = json.loads(out)
    assert len(hook["secret"]) >= 16 and sorted(hook["events"]) == ["cleared", "raised"]
    code, out, _ = run(server, "webhooks", "list")
    assert code == 0 and hook["id"] in out
    code, out, _ = run(server, "webhooks", "deliveries", hook["id"])
    assert code == 0 and "deliveries of" in out
    assert run(server, "webhooks", "delete", hook["id"])[0] == 0
    code, _, err = run(server, "webhooks", "add", "http://elsewhere.example/hook")
    assert code == 3 and "422" in err
    client.delete_alert_rule(rule.id)


def test_a_live_url_without_a_scheme_and_a_closed_port(server: LiveServer) -> None:
    out, err = io.StringIO(), io.StringIO()
    assert main(["assets", "list", "--url", server.url.removeprefix("http://")], stdout=out, stderr=err) == 0
    out, err = io.StringIO(), io.StringIO()
    code = main(["assets", "list", "--url", f"127.0.0.1:{free_port()}"], stdout=out, stderr=err)
    assert code == 4 and "hint: is the service running at http://127.0.0.1:" in err.getvalue()
    assert "retry" not in err.getvalue()  # a service that is not there is not waited for
