"""JsonBatchRoute: JSON batches answered ahead of the router, exactly as the documented route answers.

Every scenario runs twice on fresh assets with the same seed: once through the
application as built (the JSON batches go to JsonBatchRoute) and once through the
same application without it (they go to the FastAPI route), and the two must give
the same status, headers that matter and body, byte for byte (asset ids aside).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator

import pytest
from fastapi.testclient import TestClient

from app.api.routes import measurements as routes
from app.api.routes.measurements import INGEST_PATH, JsonBatchRoute
from tests.factories import asset_body, plate_measurements
from tests.helpers import assert_problem


def _without_lane(app):
    app.router.routes[:] = [r for r in app.router.routes if not isinstance(r, JsonBatchRoute)]
    return app


@pytest.fixture
def both(database_url: str) -> Iterator[dict[str, TestClient]]:
    from app.main import create_app

    with TestClient(create_app()) as lane, TestClient(_without_lane(create_app())) as plain:
        yield {"lane": lane, "plain": plain}


@pytest.fixture
def both_keyed(keyed_client: TestClient) -> Iterator[dict[str, TestClient]]:
    from app.main import create_app

    with TestClient(_without_lane(create_app())) as plain:
        yield {"lane": keyed_client, "plain": plain}


def _answers(client: TestClient, requests: list[tuple[str, Callable]]) -> list[tuple]:
    """(status, content-type, WWW-Authenticate, body with the asset id blanked) per request."""
    out = []
    for aid, send in requests:
        r = send(client, aid)
        out.append((r.status_code, r.headers.get("content-type"), r.headers.get("www-authenticate"),
                    r.content.replace(aid.encode(), b"<asset>")))
    return out


def _scenario(client: TestClient, headers: dict | None = None, **asset) -> list[tuple]:
    r = client.post("/v1/assets", json=asset_body(**asset), headers=headers)
    assert r.status_code == 201, r.text
    aid = r.json()["id"]
    ms = plate_measurements(5)

    def post(body):
        return lambda c, a: c.post(f"/v1/assets/{a}/measurements", json=body, headers=headers)

    def raw(content: bytes, content_type: str | None):
        hdrs = dict(headers or {})
        if content_type is not None:
            hdrs["content-type"] = content_type
        return lambda c, a: c.post(f"/v1/assets/{a}/measurements", content=content, headers=hdrs)

    steps = [
        post({"measurements": ms[:2]}),                                # applied
        post({"measurements": ms[2:3]}),                               # applied
        post({"measurements": ms[2:3]}),                               # duplicate
        post({"measurements": [dict(ms[1], value=ms[1]["value"] + 1e-4)]}),  # 409
        post({"measurements": [dict(ms[3], value=-1.0)]}),             # 422 (field)
        post({"measurements": [dict(ms[3], component="nope")]}),       # 422 (domain)
        post({"measurements": []}),                                    # 422
        raw(b"{", "application/json"),                                 # 422 (not JSON)
        raw(json.dumps({"measurements": [ms[3]]}).encode(), None),   # 415: no Content-Type is never read
        raw(b'{"measurements": []}', "Application/JSON; charset=utf-8"),
        raw(b"x", "text/plain"),                                       # 415, from the route
        lambda c, a: c.put(f"/v1/assets/{a}/measurements", json={}, headers=headers),  # 405, from the router
    ]
    out = _answers(client, [(aid, s) for s in steps])
    missing = client.post("/v1/assets/none/measurements", json={"measurements": ms[:1]}, headers=headers)
    out.append((missing.status_code, missing.content))
    state = client.get(f"/v1/assets/{aid}/state", headers=headers).content
    out.append(state.replace(aid.encode(), b"<asset>"))
    return out


@pytest.mark.parametrize("method", ["pf", "coupling_aware"])
def test_the_route_and_the_lane_answer_alike(both, method):
    lane, plain = (_scenario(both[k], method=method) for k in ("lane", "plain"))
    assert lane == plain
    statuses = [row[0] for row in lane[:12]]
    assert statuses == [200, 200, 200, 409, 422, 422, 422, 422, 415, 422, 415, 405]
    assert lane[12][0] == 404


def test_keys_and_tenants_alike(both_keyed):
    for headers in ({"Authorization": "Bearer k-acme"}, {"X-API-Key": "k-acme"},
                    {"authorization": "bearer k-acme", "X-API-Key": "k-zeta"}):
        lane, plain = (_scenario(both_keyed[k], headers=headers) for k in ("lane", "plain"))
        assert lane == plain
    aid = both_keyed["lane"].post("/v1/assets", json=asset_body(),
                                  headers={"X-API-Key": "k-acme"}).json()["id"]
    body = {"measurements": plate_measurements(1)}
    for headers in ({}, {"X-API-Key": "wrong"}, {"Authorization": "Basic k-acme"},
                    {"Authorization": "Bearer"}, {"X-API-Key": "k-zeta"}):
        lane, plain = (both_keyed[k].post(f"/v1/assets/{aid}/measurements", json=body, headers=headers)
                       for k in ("lane", "plain"))
        assert (lane.status_code, lane.headers.get("www-authenticate"), lane.content) == \
               (plain.status_code, plain.headers.get("www-authenticate"), plain.content)
        assert_problem(lane, 404 if headers.get("X-API-Key") == "k-zeta" else 401)
    assert both_keyed["lane"].get(f"/v1/assets/{aid}/measurements",
                                  headers={"X-API-Key": "k-acme"}).json()["total"] == 0


def _ingest_count(client: TestClient) -> float:
    """POST /measurements answered 200, as /metrics counts them under the route template."""
    prefix = f'resonance_http_requests_total{{method="POST",route="{INGEST_PATH}",status="200"}} '
    lines = [line for line in client.get("/metrics").text.splitlines() if line.startswith(prefix)]
    return float(lines[0][len(prefix):]) if lines else 0.0


def test_json_batches_take_the_lane_and_the_rest_the_route(client, monkeypatch):
    taken: list[str] = []
    original = JsonBatchRoute.handle

    async def spy(self, scope, receive, send):
        taken.append(scope["path"])
        await original(self, scope, receive, send)

    monkeypatch.setattr(JsonBatchRoute, "handle", spy)
    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    ms = plate_measurements(2)
    counted = _ingest_count(client)
    assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[:1]}).status_code == 200
    assert taken == [f"/v1/assets/{aid}/measurements"]
    r = client.post(f"/v1/assets/{aid}/measurements", content=(json.dumps(ms[1]) + "\n").encode(),
                    headers={"content-type": "application/x-ndjson"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/x-ndjson")
    assert len(taken) == 1, "an NDJSON stream went to the lane"
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == 2
    assert _ingest_count(client) == counted + 2, "the lane's requests are not counted under the route template"


def test_the_lane_is_first_and_the_route_documents_the_operation(client):
    routes_ = client.app.router.routes
    assert isinstance(routes_[0], JsonBatchRoute)
    assert sum(isinstance(r, JsonBatchRoute) for r in routes_) == 1
    operation = client.get("/openapi.json").json()["paths"][INGEST_PATH]["post"]
    assert operation["operationId"] and "application/x-ndjson" in operation["requestBody"]["content"]
    assert client.app.url_path_for("post_measurements", asset_id="a") == "/v1/assets/a/measurements"


def test_the_lane_under_a_root_path(database_url):
    from app.main import create_app

    answers = {}
    for key, app in (("lane", create_app()), ("plain", _without_lane(create_app()))):
        with TestClient(app, root_path="/api") as c:
            aid = c.post("/v1/assets", json=asset_body()).json()["id"]
            r = c.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(1)})
            answers[key] = (r.status_code, r.content.replace(aid.encode(), b"<asset>"))
    assert answers["lane"] == answers["plain"] and answers["lane"][0] == 200


def test_media_type_reads_the_header_as_the_route_does():
    """An absent header is no media type: a body without one is never read as JSON."""
    assert routes.media_type(None) == ""
    assert routes.media_type("") == ""
    assert routes.media_type(" Application/X-NDJSON ; charset=utf-8") == "application/x-ndjson"
