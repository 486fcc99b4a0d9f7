"""Two worker processes (``python -m app.serve``, as ``make run`` serves) on one SQLite
file: concurrent clients posting to the same asset through both workers apply every
measurement exactly once, in order, with estimates bit-identical to one batch on a
quiet service."""

from __future__ import annotations

import json
import re
import threading
from collections.abc import Callable
from pathlib import Path

import httpx
import pytest

from tests.factories import asset_body, plate_measurements
from tests.helpers import readout
from tests.processes import Served, ServiceProcess

WORKERS = 2
THREADS = 8
N_MEAS = 15


@pytest.fixture
def workers(service_process: Callable[..., ServiceProcess]) -> ServiceProcess:
    srv = service_process(Served, workers=WORKERS)
    srv.wait_started(WORKERS)
    return srv


POST_ROUTE = 'method="POST",route="/v1/assets/{asset_id}/measurements"'


def _metric(text: str, name: str, labels: str = "") -> float:
    pattern = rf"^{re.escape(name)}{re.escape('{' + labels + '}') if labels else ''}\s+(\S+)$"
    match = re.search(pattern, text, re.M)
    return float(match.group(1)) if match else 0.0


def _post_pids(log: Path) -> set[int]:
    """Pids of the workers that logged an answered measurement POST."""
    pids = set()
    for line in log.read_text().splitlines():
        try:
            entry = json.loads(line)
        except ValueError:
            continue  # uvicorn's own lines
        if entry.get("method") == "POST" and str(entry.get("path", "")).endswith("/measurements"):
            pids.add(entry["pid"])
    return pids


def test_two_workers_apply_each_measurement_once_in_order(workers: ServiceProcess):
    base = workers.url
    ms = plate_measurements(N_MEAS, step=60.0)
    body = asset_body(method="pf", n_particles=500)

    def create(name: str) -> str:
        r = httpx.post(f"{base}/v1/assets", json={**body, "name": name})
        assert r.status_code == 201, r.text
        return r.json()["id"]

    shared = create("shared")
    own = [create(f"own-{i}") for i in range(THREADS)]
    errors: list[str] = []
    applied = [0] * THREADS
    start = threading.Barrier(2 * THREADS)

    def post_series(aid: str, i: int | None) -> None:
        # Its own client: its own keep-alive connection, so threads spread over the workers.
        with httpx.Client(base_url=base, timeout=30) as http:
            start.wait()
            for m in ms:
                r = http.post(f"/v1/assets/{aid}/measurements", json={"measurements": [m]})
                if r.status_code != 200:
                    errors.append(f"{r.status_code} {r.text}")
                    return
                if i is not None:
                    applied[i] += r.json()["applied"]

    threads = [threading.Thread(target=post_series, args=(shared, i)) for i in range(THREADS)]
    threads += [threading.Thread(target=post_series, args=(aid, None)) for aid in own]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not any(t.is_alive() for t in threads), "a client thread hung"
    assert errors == []
    assert sum(applied) == N_MEAS, f"applied {applied}: a measurement was applied twice or lost"

    reference = create("reference")
    r = httpx.post(f"{base}/v1/assets/{reference}/measurements", json={"measurements": ms}, timeout=60)
    assert r.status_code == 200 and r.json()["applied"] == N_MEAS
    expected = readout(base, reference)
    cycles = [m["cycles"] for m in ms]
    values = [m["value"] for m in ms]
    for aid in [shared, *own]:
        stored = httpx.get(f"{base}/v1/assets/{aid}/measurements", params={"limit": 100}).json()
        assert stored["total"] == N_MEAS
        assert [m["cycles"] for m in stored["items"]] == cycles
        assert [m["value"] for m in stored["items"]] == values
        assert httpx.get(f"{base}/v1/assets/{aid}/history").json()["total"] == N_MEAS
        assert readout(base, aid) == expected, f"asset {aid} differs from the one-batch reference"

    # Both workers served the writes, and /metrics sums them whichever worker answers.
    assert len(_post_pids(workers.log)) == WORKERS, "a worker stayed idle"
    for _ in range(4):  # fresh connections, accepted by either worker
        text = httpx.get(f"{base}/metrics", headers={"connection": "close"}).text
        assert _metric(text, "resonance_http_requests_total", POST_ROUTE + ',status="200"') == 2 * THREADS * N_MEAS + 1
        assert _metric(text, "resonance_measurements_applied_total") == N_MEAS * (THREADS + 2)
        assert _metric(text, "resonance_active_assets") == THREADS + 2
