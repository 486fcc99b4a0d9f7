"""Log-structured sessions across processes: a snapshot written by one worker and the records after
it replayed by the other (``python -m app.serve --workers 2`` on one SQLite file), and a server
killed with SIGKILL between snapshots. Each is compared with a run of the same records on this
machine in this test (a batch, and a replay), bit for bit."""

from __future__ import annotations

import json
import os
import random
import re
import signal
import sqlite3
import threading
import time
from pathlib import Path

import httpx
import pytest

from tests.factories import asset_body, plate_crack, plate_measurements
from tests.processes import Served


def _request(conn, method: str, path: str, body: dict | None = None) -> dict:
    conn.request(method, path, json.dumps(body) if body is not None else None,
                 {"Content-Type": "application/json"} if body is not None else {})
    response = conn.getresponse()
    data = response.read()
    assert response.status in (200, 201), data
    return json.loads(data)


def _stored(db: Path, aid: str) -> dict[str, tuple[int, int]]:
    """Component → (snapshot_seq, records after it), read from the file past the service."""
    with sqlite3.connect(db) as conn:
        rows = conn.execute(
            "SELECT c.id, c.snapshot_seq, (SELECT count(*) FROM measurements m WHERE m.asset_id = c.asset_id "
            "AND m.component_id = c.id AND m.retracted_at IS NULL AND m.seq > c.snapshot_seq) "
            "FROM components c WHERE c.asset_id = ?", (aid,)).fetchall()
    return {r[0]: (int(r[1]), int(r[2])) for r in rows}


def _until(condition, timeout: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return condition()


def _replayed_sum(conn) -> float:
    conn.request("GET", "/metrics")
    text = conn.getresponse().read().decode()
    found = re.search(r"^resonance_session_records_replayed_sum\s+(\S+)$", text, re.M)
    return float(found.group(1)) if found else 0.0


def test_a_snapshot_written_by_one_worker_and_its_tail_replayed_by_another(tmp_path: Path, monkeypatch):
    monkeypatch.setenv("SNAPSHOT_EVERY", "3")
    monkeypatch.setenv("SNAPSHOT_INTERVAL_S", "3600")
    served = Served(tmp_path, workers=2)
    try:
        served.wait_started(2)
        first = served.connect()
        pid_first = served.worker_of(first)
        others = []
        while True:  # the balancer gives a new connection to the worker holding the fewest
            other = served.connect()
            if served.worker_of(other) != pid_first:
                break
            others.append(other)
        db = tmp_path / "serve.db"
        readings = plate_measurements(14, step=70.0)
        body = asset_body("shared", method="coupling_aware", n_particles=300)
        aid = _request(first, "POST", "/v1/assets", body)["id"]

        def post_settled(conn, m: dict) -> None:
            """One reading, then until the snapshot it made due (every 3rd) is written."""
            _request(conn, "POST", f"/v1/assets/{aid}/measurements", {"measurements": [m]})
            assert _until(lambda: _stored(db, aid)["c1"][1] < 3), _stored(db, aid)

        for m in readings[:8]:
            post_settled(first, m)
        assert _stored(db, aid)["c1"] == (6, 2)
        before = _replayed_sum(other)
        # the other worker has never held the asset: the first worker's snapshot and 2 records after it
        midway = _request(other, "GET", f"/v1/assets/{aid}/state")
        assert _replayed_sum(other) - before == 2
        for m in readings[8:12]:
            post_settled(other, m)
        assert _stored(db, aid)["c1"] == (12, 0)
        # back on the first worker: its cached session is stale, so it loads the other's snapshot
        for m in readings[12:]:
            _request(first, "POST", f"/v1/assets/{aid}/measurements", {"measurements": [m]})
        final = _request(first, "GET", f"/v1/assets/{aid}/state")

        reference = _request(first, "POST", "/v1/assets", asset_body("reference", method="coupling_aware",
                                                                     n_particles=300))["id"]
        _request(first, "POST", f"/v1/assets/{reference}/measurements", {"measurements": readings[:8]})
        assert _request(other, "GET", f"/v1/assets/{reference}/state")["components"] == midway["components"]
        _request(other, "POST", f"/v1/assets/{reference}/measurements", {"measurements": readings[8:]})
        assert _request(first, "GET", f"/v1/assets/{reference}/state")["components"] == final["components"]
        assert _request(other, "POST", f"/v1/assets/{aid}/replay")["components"] == final["components"]
        for conn in (first, other, *others):
            conn.close()
    finally:
        served.stop()


KILLS, READINGS, EVERY = 5, 90, 16


def _readings(component: str, offset: int) -> list[dict]:
    step = 1500.0 / READINGS
    return [{"component": component, "cycles": step * (i + 1), "id": f"{component}-{offset}-{i}",
             "value": round(plate_crack(step * (i + 1)) + offset * 1e-5 * ((-1) ** i), 8)} for i in range(READINGS)]


def test_kill_minus_nine_between_snapshots_loses_nothing_and_stays_bit_for_bit(tmp_path: Path, monkeypatch):
    """Two workers, three clients streaming with their ids (two assets of their own, two components of
    a third), the process group killed at random instants; at each kill some component holds records
    after its snapshot (checked in the file). Every reading ends up stored once, and every asset
    equals a replay of its records and a fresh asset given them in one batch."""
    monkeypatch.setenv("SNAPSHOT_EVERY", str(EVERY))
    monkeypatch.setenv("SNAPSHOT_INTERVAL_S", "3600")
    served = Served(tmp_path, workers=2)
    served.wait_started(2)
    db = tmp_path / "serve.db"
    url = [served.url]
    body = {"n_particles": 200, "method": "pf"}
    own = [httpx.post(f"{served.url}/v1/assets", json=asset_body(f"own-{k}", seed=k + 3, **body)).json()["id"]
           for k in range(2)]
    shared = httpx.post(f"{served.url}/v1/assets", json=asset_body("shared", seed=5, components=["left", "right"],
                                                                  **body)).json()["id"]
    plans = [(own[0], _readings("c1", 0)), (own[1], _readings("c1", 1)),
             (shared, _readings("left", 2)), (shared, _readings("right", 3))]
    acked: list[list[dict]] = [[] for _ in plans]
    stop = threading.Event()

    def stream(asset: str, ms: list[dict], got: list[dict]) -> None:
        for m in ms:
            while not stop.is_set():
                try:
                    r = httpx.post(f"{url[0]}/v1/assets/{asset}/measurements", json={"measurements": [m]}, timeout=10)
                except httpx.HTTPError:
                    time.sleep(0.05)
                    continue
                if r.status_code == 200:
                    got.append(m)
                    time.sleep(0.02)
                    break
                assert r.status_code == 503, r.text
                time.sleep(0.05)

    threads = [threading.Thread(target=stream, args=(aid, ms, acked[i]), daemon=True)
               for i, (aid, ms) in enumerate(plans)]
    for t in threads:
        t.start()
    rng = random.Random(20261227)
    between = 0
    try:
        for _ in range(KILLS):
            time.sleep(rng.uniform(0.4, 1.2))
            os.killpg(served.proc.pid, signal.SIGKILL)
            served.proc.wait(timeout=10)
            tails = [tail for aid in (*own, shared) for _, tail in _stored(db, aid).values()]
            between += any(tail > 0 for tail in tails)
            served = Served(tmp_path, workers=2)
            served.wait_started(2)
            url[0] = served.url
        assert between == KILLS, "a kill came when every component's snapshot held all of its records"
        for t in threads:
            t.join(timeout=120)
        assert not any(t.is_alive() for t in threads), "a client did not finish"
        for (_, ms), got in zip(plans, acked, strict=True):
            assert [m["id"] for m in got] == [m["id"] for m in ms]
        base = served.url
        for aid in (*own, shared):
            stored = httpx.get(f"{base}/v1/assets/{aid}/measurements", params={"limit": 1000}).json()["items"]
            expected = [m for (a, ms) in plans if a == aid for m in ms]
            assert sorted(m["id"] for m in stored) == sorted(m["id"] for m in expected), "lost or doubled"
            state = httpx.get(f"{base}/v1/assets/{aid}/state").json()
            assert httpx.post(f"{base}/v1/assets/{aid}/replay", timeout=60).json() == state
            name, seed = ("shared", 5) if aid == shared else (f"own-{own.index(aid)}", own.index(aid) + 3)
            components = ["left", "right"] if aid == shared else None
            twin = httpx.post(f"{base}/v1/assets", json=asset_body(name, seed=seed, components=components,
                                                                   **body)).json()["id"]
            ordered = [{k: v for k, v in m.items() if k != "id"} for m in sorted(stored, key=lambda m: m["seq"])]
            ordered = [{"component": m["component"], "cycles": m["cycles"], "value": m["value"]} for m in ordered]
            assert httpx.post(f"{base}/v1/assets/{twin}/measurements", json={"measurements": ordered},
                              timeout=60).status_code == 200
            twin_state = httpx.get(f"{base}/v1/assets/{twin}/state").json()
            assert twin_state["components"] == state["components"], f"asset {aid} differs from one batch"
    finally:
        stop.set()
        if served.proc.poll() is None:
            os.killpg(served.proc.pid, signal.SIGKILL)
            served.proc.wait(timeout=10)


pytestmark = pytest.mark.filterwarnings("ignore::ResourceWarning")
