"""Crash torture: a real server with two workers, five clients streaming (four to their own
assets, two to two components of one asset), the whole process group killed with SIGKILL at
ten random instants and restarted on the same database. At the end every acknowledged
measurement is stored exactly once, every reading of every client is stored, and each asset's
state equals an uninterrupted run's (a replay of the stored readings) bit for bit."""

from __future__ import annotations

import os
import random
import signal
import threading
import time
from pathlib import Path

import httpx

from tests.factories import asset_body, plate_crack
from tests.processes import Served

WORKERS, KILLS, READINGS = 2, 10, 300
#: Pause between a client's readings, so the streams last through every kill.
PACE_S = 0.03


def _readings(component: str, offset: float) -> list[dict]:
    step = 1500.0 / READINGS  # the plate's crack grows from 10 to about 16 mm in 1,500 cycles
    return [{"component": component, "cycles": step * (i + 1), "id": f"{component}-{offset}-{i}",
             "value": round(plate_crack(step * (i + 1)) + offset * 1e-5 * ((-1) ** i), 8)} for i in range(READINGS)]


class Target:
    """The server's current URL; clients read it again after every failure."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.lock = threading.Lock()

    def get(self) -> str:
        with self.lock:
            return self.url

    def set(self, url: str) -> None:
        with self.lock:
            self.url = url


def _stream(target: Target, asset: str, readings: list[dict], acked: list[dict], stop: threading.Event) -> None:
    """Send each reading until it is acknowledged (200), then the next: what a careful client does."""
    for m in readings:
        while not stop.is_set():
            try:
                r = httpx.post(f"{target.get()}/v1/assets/{asset}/measurements", json={"measurements": [m]},
                               timeout=10)
            except httpx.HTTPError:
                time.sleep(0.05)
                continue
            if r.status_code == 200:
                acked.append(m)
                time.sleep(PACE_S)
                break
            assert r.status_code in (503,), r.text  # an unavailable database during start-up only
            time.sleep(0.05)


def test_kill_minus_nine_at_ten_instants_loses_nothing_and_doubles_nothing(tmp_path: Path):
    served = Served(tmp_path, workers=WORKERS)
    served.wait_started(WORKERS)
    target = Target(served.url)
    assets = []
    for k in range(4):
        r = httpx.post(f"{served.url}/v1/assets", json=asset_body(name=f"a{k}", n_particles=200, seed=k + 1))
        assets.append(r.json()["id"])
    shared = httpx.post(f"{served.url}/v1/assets", json=asset_body(name="shared", n_particles=200, seed=9,
                                                                 components=["left", "right"])).json()["id"]
    plans = [(aid, _readings("c1", k)) for k, aid in enumerate(assets)]
    plans += [(shared, _readings("left", 5)), (shared, _readings("right", 6))]
    acked: list[list[dict]] = [[] for _ in plans]
    stop = threading.Event()
    threads = [threading.Thread(target=_stream, args=(target, aid, ms, acked[i], stop), daemon=True)
               for i, (aid, ms) in enumerate(plans)]
    for t in threads:
        t.start()
    rng = random.Random(20261218)
    mid_stream = 0
    try:
        for _ in range(KILLS):
            time.sleep(rng.uniform(0.2, 0.8))
            mid_stream += any(len(got) < READINGS for got in acked)
            os.killpg(served.proc.pid, signal.SIGKILL)
            served.proc.wait(timeout=10)
            served = Served(tmp_path, workers=WORKERS)
            served.wait_started(WORKERS)
            target.set(served.url)
        assert mid_stream == KILLS, "some kills came after the clients had finished"
        for t in threads:
            t.join(timeout=90)
        assert not any(t.is_alive() for t in threads), "a client did not finish"
        for (_, ms), got in zip(plans, acked, strict=True):
            assert [m["id"] for m in got] == [m["id"] for m in ms]
        url = served.url
        for aid in [*assets, shared]:
            stored = httpx.get(f"{url}/v1/assets/{aid}/measurements", params={"limit": 1000}).json()["items"]
            expected = [m for (a, ms) in plans if a == aid for m in ms]
            assert sorted(m["id"] for m in stored) == sorted(m["id"] for m in expected), "lost or doubled"
            state = httpx.get(f"{url}/v1/assets/{aid}/state").json()
            replayed = httpx.post(f"{url}/v1/assets/{aid}/replay", timeout=60).json()
            assert state == replayed, f"asset {aid} differs from an uninterrupted run"
    finally:
        stop.set()
        if served.proc.poll() is None:
            os.killpg(served.proc.pid, signal.SIGKILL)
            served.proc.wait(timeout=10)
