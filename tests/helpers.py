"""Helpers shared by test modules: free ports, problem+json checks, cache resets, fleets.

Test modules import these from here rather than from each other, so a test
module can be read, moved or deleted without breaking another.
"""

from __future__ import annotations

import io
import json
import socket
import threading
import time
from typing import Any

import httpx
from sqlalchemy import create_engine, text

from app.config import get_settings
from app.db import session as db_session
from tests.factories import asset_body, fleet_paths, plate_model

#: Applications already built, by their settings (the database aside); see :func:`shared_app`.
_APPS: dict[str, Any] = {}


def shared_app() -> Any:
    """The application for the current settings, built once per distinct configuration.

    FastAPI builds each included route's request models (pydantic adapters) on an application's first
    request to its router, so a new application per test paid that again and again: a test whose three
    requests touch two routers cost 550 ms of CPU under a profiler, 60 % of it in that build. Settings
    that ``create_app`` reads (the middleware's limits) are part of the key, so a test that changes one
    gets an application of its own; the database is not (each test's engine comes from the settings at
    request time, and :func:`clear_caches` drops it). Tests that change the application itself build
    their own with ``create_app()``.
    """
    from app.main import create_app

    key = get_settings().model_dump_json(exclude={"database_url"})
    app = _APPS.get(key)
    if app is None:
        app = _APPS[key] = create_app()
    return app


def free_port() -> int:
    """A loopback TCP port that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def assert_problem(r: Any, status: int, loc: list | tuple | None = None) -> dict[str, Any]:
    """Check an RFC 9457 problem response (and, with ``loc``, that a field error starts there)."""
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    body = r.json()
    assert {"type", "title", "status", "detail"} <= body.keys()
    assert body["status"] == status
    if loc is not None:
        assert any(list(e["loc"][: len(loc)]) == list(loc) for e in body["errors"]), body["errors"]
    return body


def clear_caches() -> None:
    """Forget cached settings and database engines (after the environment changed), and the
    snapshots queued for the database before."""
    from app.services.snapshots import SNAPSHOTTER

    SNAPSHOTTER.reset()
    get_settings.cache_clear()
    if db_session.get_engine.cache_info().currsize:
        db_session.get_engine().dispose()
    db_session.get_engine.cache_clear()
    db_session.get_sessionmaker.cache_clear()


def create_at_once(client: Any, n: int, headers: dict[str, str] | None = None) -> list[int]:
    """Statuses of ``n`` asset creations released at the same instant from ``n`` threads."""
    statuses: list[int] = []
    start = threading.Barrier(n)

    def create(i: int) -> None:
        start.wait()
        statuses.append(client.post("/v1/assets", json=asset_body(f"racer-{i}"), headers=headers).status_code)

    threads = [threading.Thread(target=create, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return statuses


def settle_snapshots() -> None:
    """Wait until the snapshots this process queued are written (app.services.snapshots)."""
    from app.services.snapshots import SNAPSHOTTER

    assert SNAPSHOTTER.drain(60), "the queued snapshots were not written within a minute"


def stored_state(database_url: str, asset_id: str) -> bytes:
    """The stored snapshot of the (single) component of ``asset_id``, read past the service."""
    engine = create_engine(database_url)
    with engine.connect() as conn:
        blob = conn.execute(text("SELECT state FROM components WHERE asset_id = :a"), {"a": asset_id}).scalar_one()
    engine.dispose()
    return blob


def store_state(database_url: str, asset_id: str, blob: bytes) -> None:
    """Overwrite the stored snapshot of ``asset_id``'s component past the service (to damage it)."""
    engine = create_engine(database_url)
    with engine.begin() as conn:
        conn.execute(text("UPDATE components SET state = :s WHERE asset_id = :a"), {"s": blob, "a": asset_id})
    engine.dispose()


def poll(client: Any, location: str, headers: dict[str, str] | None = None,
         timeout_s: float = 60.0) -> dict[str, Any]:
    """GET ``location`` until its ``status`` is no longer ``running`` (or the time is up)."""
    deadline = time.monotonic() + timeout_s
    while True:
        r = client.get(location, headers=headers)
        assert r.status_code == 200, r.text
        if r.json()["status"] != "running" or time.monotonic() > deadline:
            return r.json()
        time.sleep(0.05)


def member_model() -> dict[str, Any]:
    """The model of every synthetic fleet member (an infinite plate)."""
    return plate_model()


#: ``build_fleet`` arguments for a fleet whose readings support a disturbance (an OU log-rate
#: deviation of sd 0.25 and a memory of a tenth of the span; its fit's AIC gain is about 11).
DISTURBED_FLEET: dict[str, Any] = {"n": 4, "seed": 7, "readings": 40, "a_end": 0.03, "disturbance": (0.25, 0.1)}


def build_fleet(client: Any, name: str, *, n: int = 5, seed: int = 1, per_asset: int = 2, readings: int = 20,
                a_end: float = 0.04, disturbance: tuple[float, float] | None = None,
                headers: dict[str, str] | None = None) -> dict[str, Any]:
    """Post ``n`` members of fleet ``name`` (``per_asset`` components per asset, the label on the
    asset) with their readings (:func:`fleet_paths`); returns {"assets": [...], "members": {key:
    (theta, readings)}}.  The default fleet has no disturbance, so its fit finds none."""
    paths = fleet_paths(n, seed, readings=readings, a_end=a_end, disturbance=disturbance)
    assets, members = [], {}
    for start in range(0, n, per_asset):
        chunk = paths[start:start + per_asset]
        body = {"name": f"{name}-{start}", "seed": start, "fleet": name,
                "components": [{"id": f"c{k}", "model": member_model(),
                                "estimator": {"method": "pf", "n_particles": 100}} for k in range(len(chunk))]}
        r = client.post("/v1/assets", json=body, headers=headers)
        assert r.status_code == 201, r.text
        aid = r.json()["id"]
        batch = [{"component": f"c{k}", "cycles": x, "value": v}
                 for k, (_, rs) in enumerate(chunk) for x, v in rs]
        r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": batch}, headers=headers)
        assert r.status_code == 200 and r.json()["applied"] == len(batch), r.text
        assets.append(aid)
        for k, (theta, rs) in enumerate(chunk):
            members[f"{aid}/c{k}"] = (theta, rs)
    return {"assets": assets, "members": members}


def from_fleet_component(cid: str, name: str, **model_extra: Any) -> dict[str, Any]:
    """A component whose prior and noise levels come ``from_fleet`` ``name``."""
    model = member_model()
    del model["measurement_noise_m"]
    model["prior"] = {"from_fleet": name, "crack_m": {"mean": 0.01, "sd": 0.0}}
    model.update(model_extra)
    return {"id": cid, "model": model, "estimator": {"method": "pf", "n_particles": 100}}


class MockService:
    """An ``httpx.MockTransport`` handler for CLI tests: records every request and answers in turn (the last
    answer repeats), each answer a body or a function of the request."""

    def __init__(self, *answers: tuple[int, object]) -> None:
        self.answers, self.requests = list(answers), []

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.requests.append(request)
        status, body = self.answers.pop(0) if len(self.answers) > 1 else self.answers[0]
        if callable(body):
            body = body(request)
        kind = "application/problem+json" if status >= 400 else "application/json"
        return httpx.Response(status, json=body, headers={"Content-Type": kind})

    def bodies(self) -> list[object]:
        return [json.loads(r.content) for r in self.requests]


def run_cli(argv: list[str], service: MockService) -> tuple[int, str, str]:
    """``resonance argv`` against ``service``: (exit code, stdout, stderr)."""
    from app.cli import main

    out, err = io.StringIO(), io.StringIO()
    code = main(argv, transport=httpx.MockTransport(service), stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def readout(base: str, aid: str) -> tuple[dict, dict]:
    """An asset's state and RUL from a live service at ``base``, without the asset's id (to compare two)."""
    state = httpx.get(f"{base}/v1/assets/{aid}/state").json()
    rul = httpx.get(f"{base}/v1/assets/{aid}/rul").json()
    state.pop("asset_id")
    rul.pop("asset_id")
    return state, rul
