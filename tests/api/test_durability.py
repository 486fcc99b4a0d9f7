"""A real uvicorn server on loopback, killed with SIGKILL and restarted on the
same database: nothing acknowledged is lost, nothing is applied twice, and the
estimates equal an uninterrupted run bit for bit."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import httpx
import pytest

from tests.factories import asset_body, plate_measurements
from tests.helpers import readout
from tests.processes import ServiceProcess


@pytest.fixture
def server(service_process: Callable[..., ServiceProcess]) -> ServiceProcess:
    """One uvicorn process on a loopback port, killed and started again by the tests."""
    return service_process(database="durable.db", grace_s=10)


def _post_one(base: str, aid: str, m: dict) -> httpx.Response:
    return httpx.post(f"{base}/v1/assets/{aid}/measurements", json={"measurements": [m]}, timeout=30)


def _kill_while_streaming(server: ServiceProcess, send: Callable[[dict], httpx.Response], items: list[dict], key: str,
                          after: int) -> list:
    """Send ``items`` one by one from a thread, each until answered, and kill the server once ``after`` of
    them were acknowledged (200); restart it. The ``key`` of every acknowledged item."""
    acknowledged: list = []

    def stream() -> None:
        for item in items:
            try:
                answer = send(item)
            except httpx.HTTPError:
                return
            if answer.status_code == 200:
                acknowledged.append(item[key])

    worker = threading.Thread(target=stream)
    worker.start()
    while len(acknowledged) < after:
        time.sleep(0.005)
    server.kill()
    worker.join()
    server.start()
    return acknowledged


def test_kill_and_restart_equals_uninterrupted_run(server: ServiceProcess):
    ms = plate_measurements(10)
    body = asset_body(method="coupling_aware", n_particles=500)
    killed = httpx.post(f"{server.url}/v1/assets", json=body).json()["id"]
    for m in ms[:5]:
        assert _post_one(server.url, killed, m).status_code == 200
    server.kill()
    server.start()
    for m in ms[5:]:
        assert _post_one(server.url, killed, m).status_code == 200
    uninterrupted = httpx.post(f"{server.url}/v1/assets", json=body).json()["id"]
    for m in ms:
        assert _post_one(server.url, uninterrupted, m).status_code == 200
    assert readout(server.url, killed) == readout(server.url, uninterrupted)


def test_kill_at_any_instant_loses_nothing_acknowledged(server: ServiceProcess):
    ms = plate_measurements(40, step=25.0)
    body = asset_body(method="pf", n_particles=2000)
    aid = httpx.post(f"{server.url}/v1/assets", json=body).json()["id"]
    acknowledged = _kill_while_streaming(server, lambda m: _post_one(server.url, aid, m), ms, "cycles", 12)
    stored = httpx.get(f"{server.url}/v1/assets/{aid}/measurements", params={"limit": 1000}).json()
    cycles = [m["cycles"] for m in stored["items"]]
    assert set(acknowledged) <= set(cycles), "an acknowledged measurement was lost"
    assert cycles == sorted(set(cycles)), "a measurement was stored twice or out of order"
    # Re-sending everything after the restart applies each missing one exactly once.
    for m in ms:
        assert _post_one(server.url, aid, m).status_code == 200
    stored = httpx.get(f"{server.url}/v1/assets/{aid}/measurements", params={"limit": 1000}).json()
    assert [m["cycles"] for m in stored["items"]] == [m["cycles"] for m in ms]
    reference = httpx.post(f"{server.url}/v1/assets", json=body).json()["id"]
    httpx.post(f"{server.url}/v1/assets/{reference}/measurements", json={"measurements": ms}, timeout=60)
    assert readout(server.url, aid) == readout(server.url, reference)


def _load_records(n: int) -> list[dict]:
    """Load records every 30 cycles, alternating ±10 % of the creation load, each with an id."""
    return [{"component": "c1", "cycles": 30.0 * (k + 1), "id": f"load-{k}",
             "load": {"delta_sigma_mpa": 75.0 * (1.1 if k % 2 else 0.9)}} for k in range(n)]


def test_late_load_records_acknowledged_before_a_kill_survive_it_and_replay_bit_for_bit(server: ServiceProcess):
    """Each record lands before the last reading, so each replays the component; the process is killed
    while they stream. Every acknowledged record is stored once, and after the rest is re-sent the state
    equals a component that got every record before its readings."""
    ms = plate_measurements(10)
    records = _load_records(30)
    body = asset_body(method="coupling_aware", n_particles=500)
    aid = httpx.post(f"{server.url}/v1/assets", json=body).json()["id"]
    assert httpx.post(f"{server.url}/v1/assets/{aid}/measurements", json={"measurements": ms},
                      timeout=30).status_code == 200
    acknowledged = _kill_while_streaming(
        server, lambda r: httpx.post(f"{server.url}/v1/assets/{aid}/loads", json={"loads": [r]}, timeout=30),
        records, "id", 8)
    stored = httpx.get(f"{server.url}/v1/assets/{aid}/loads", params={"limit": 1000}).json()["items"]
    ids = [r["id"] for r in stored]
    assert set(acknowledged) <= set(ids), "an acknowledged load record was lost"
    assert len(ids) == len(set(ids)), "a load record was stored twice"
    again = httpx.post(f"{server.url}/v1/assets/{aid}/loads", json={"loads": records}, timeout=60).json()
    assert again["duplicates"] == len(ids) and again["applied"] == len(records) - len(ids)
    reference = httpx.post(f"{server.url}/v1/assets", json=body).json()["id"]
    httpx.post(f"{server.url}/v1/assets/{reference}/loads", json={"loads": records}, timeout=60)
    httpx.post(f"{server.url}/v1/assets/{reference}/measurements", json={"measurements": ms}, timeout=60)
    assert readout(server.url, aid) == readout(server.url, reference)


def test_a_kill_during_revisions_with_bound_components_tears_nothing(server: ServiceProcess):
    """Revisions alternate between two definitions while the process is killed: every stored revision has
    all its components' reconfiguration records and none has more, and each component's settings, stored
    session and replay agree with the last revision (SPEC §8.1)."""
    from tests.factories import plate_model, steam_turbine, without_tank_coupling

    url = server.url
    system = httpx.post(f"{url}/v1/systems", json=steam_turbine()).json()["id"]
    bound = {"rotor": "f4", "tank": "f11", "pump": "f9"}
    assets = []
    for k in range(3):
        body = {"name": f"turbine-{k}", "system_id": system, "particle_budget": 3000, "seed": k,
                "components": [{"id": cid, "unit_id": unit, "model": plate_model(),
                                "estimator": {"method": "coupling_aware"}} for cid, unit in bound.items()]}
        aid = httpx.post(f"{url}/v1/assets", json=body).json()["id"]
        ms = [{**m, "component": cid} for cid in bound for m in plate_measurements(5)]
        r = httpx.post(f"{url}/v1/assets/{aid}/measurements", json={"measurements": ms}, timeout=30)
        assert r.status_code == 200
        assets.append(aid)
    definitions = [without_tank_coupling(), steam_turbine()] * 8
    items = [{"n": i, "definition": d} for i, d in enumerate(definitions)]
    acknowledged = _kill_while_streaming(
        server, lambda item: httpx.put(f"{url}/v1/systems/{system}", json=item["definition"], timeout=30),
        items, "n", 4)
    revisions = httpx.get(f"{url}/v1/systems/{system}/revisions", params={"limit": 100}).json()
    stored = revisions["total"]
    assert stored - 1 >= len(acknowledged), "an acknowledged revision was lost"
    current = httpx.get(f"{url}/v1/systems/{system}").json()
    assert current["revision"] == stored
    for aid in assets:
        comps = {c["id"]: c for c in httpx.get(f"{url}/v1/assets/{aid}").json()["components"]}
        state = {c["id"]: c for c in httpx.get(f"{url}/v1/assets/{aid}/state").json()["components"]}
        for cid in bound:
            records = httpx.get(f"{url}/v1/assets/{aid}/components/{cid}/life-records").json()["items"]
            assert [r["revision"] for r in records] == list(range(2, stored + 1)), (aid, cid)
            last = records[-1]
            assert comps[cid]["n_particles"] == last["n_particles"]["after"] == state[cid]["n_particles"]
        before = httpx.get(f"{url}/v1/assets/{aid}/state").json()
        assert httpx.post(f"{url}/v1/assets/{aid}/replay", timeout=60).status_code == 200
        assert httpx.get(f"{url}/v1/assets/{aid}/state").json() == before
