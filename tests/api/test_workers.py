"""Two uvicorn worker processes on one SQLite file: concurrent clients posting to
the same asset through both workers apply every measurement exactly once, in
order, with estimates bit-identical to one batch on a quiet service."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from app.db.migrations import upgrade_to_head
from tests.api.test_durability import _free_port
from tests.factories import asset_body, plate_measurements

REPO = Path(__file__).resolve().parents[2]
WORKERS = 2
THREADS = 8
N_MEAS = 15


class Workers:
    """``uvicorn --workers 2`` in its own process group (so every worker can be stopped)."""

    def __init__(self, database_url: str, log: Path) -> None:
        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {**os.environ, "DATABASE_URL": database_url, "LOG_LEVEL": "WARNING"}
        env.pop("PHM_API_KEYS", None)
        with log.open("ab") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1",
                 "--port", str(self.port), "--workers", str(WORKERS), "--log-level", "warning"],
                cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        self.log = log

    def wait_ready(self) -> None:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                break
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1).status_code == 200:
                    time.sleep(3)  # the first worker answers; give the second one time to start
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        raise RuntimeError(f"workers did not start: {self.log.read_text()[-2000:]}")

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=10)


@pytest.fixture
def workers(tmp_path: Path) -> Iterator[Workers]:
    url = f"sqlite:///{tmp_path / 'workers.db'}"
    upgrade_to_head(url)
    srv = Workers(url, tmp_path / "workers.log")
    try:
        srv.wait_ready()
        yield srv
    finally:
        srv.stop()


def _readout(base: str, aid: str) -> tuple[dict, dict]:
    state = httpx.get(f"{base}/v1/assets/{aid}/state").json()
    rul = httpx.get(f"{base}/v1/assets/{aid}/rul").json()
    state.pop("asset_id")
    rul.pop("asset_id")
    return state, rul


POST_ROUTE = 'method="POST",route="/v1/assets/{asset_id}/measurements"'


def _metric(text: str, name: str, labels: str = "") -> float:
    pattern = rf"^{re.escape(name)}{re.escape('{' + labels + '}') if labels else ''}\s+(\S+)$"
    match = re.search(pattern, text, re.M)
    return float(match.group(1)) if match else 0.0


def _per_worker(base: str, tries: int = 80) -> dict[float, tuple[float, float]]:
    """Each worker's (measurement POSTs answered 200, measurements applied), keyed by the
    worker's summed POST latency (a float no two processes share). Scrapes use fresh
    connections, each accepted by some worker, and do not change these numbers."""
    seen: dict[float, tuple[float, float]] = {}
    for _ in range(tries):
        text = httpx.get(f"{base}/metrics", headers={"connection": "close"}).text
        key = _metric(text, "resonance_http_request_duration_seconds_sum", POST_ROUTE)
        seen[key] = (_metric(text, "resonance_http_requests_total", POST_ROUTE + ',status="200"'),
                     _metric(text, "resonance_measurements_applied_total"))
        if len(seen) == WORKERS:
            break
    return seen


def test_two_workers_apply_each_measurement_once_in_order(workers: Workers):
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
    expected = _readout(base, reference)
    cycles = [m["cycles"] for m in ms]
    values = [m["value"] for m in ms]
    for aid in [shared, *own]:
        stored = httpx.get(f"{base}/v1/assets/{aid}/measurements", params={"limit": 100}).json()
        assert stored["total"] == N_MEAS
        assert [m["cycles"] for m in stored["items"]] == cycles
        assert [m["value"] for m in stored["items"]] == values
        assert httpx.get(f"{base}/v1/assets/{aid}/history").json()["total"] == N_MEAS
        assert _readout(base, aid) == expected, f"asset {aid} differs from the one-batch reference"

    # Both workers really served the writes: their counters add up to every request.
    per_worker = _per_worker(base)
    assert len(per_worker) == WORKERS, f"saw {len(per_worker)} worker(s) answer /metrics"
    posts = sum(p for p, _ in per_worker.values())
    applied_total = sum(a for _, a in per_worker.values())
    assert posts == 2 * THREADS * N_MEAS + 1 and applied_total == N_MEAS * (THREADS + 2)
    assert all(p > 0 and a > 0 for p, a in per_worker.values()), f"a worker stayed idle: {per_worker}"
