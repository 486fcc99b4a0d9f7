"""Every method of ``ResonanceClient`` and ``AsyncResonanceClient`` against a live service on loopback."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

from app.client import (
    AsyncResonanceClient,
    ResonanceClient,
    ResonanceConnectionError,
    ResonanceError,
    RetryPolicy,
)
from app.client.models import (
    AllocationPublic,
    AssetPublic,
    AssetRul,
    AssetsPublic,
    AssetState,
    ComponentRebound,
    CouplingPublic,
    CrackPrior,
    Estimate,
    FleetFitPublic,
    FleetsPublic,
    GraphPublic,
    Health,
    HistoryPublic,
    LifeRecordsPublic,
    MeasurementChanged,
    MeasurementChangesPublic,
    MeasurementIn,
    MeasurementsApplied,
    MeasurementsPublic,
    Problem,
    Readiness,
    RenewalStored,
    SystemCreated,
    SystemImported,
    SystemPublic,
    SystemsPublic,
)
from tests.factories import (
    ACK_A0,
    asset_body,
    chain_system,
    fleet_paths,
    plate_measurements,
    plate_model,
    steam_turbine,
)
from tests.processes import LiveServer

MISSING = "00000000-0000-0000-0000-000000000000"


def _problem(exc: pytest.ExceptionInfo[ResonanceError], status: int) -> ResonanceError:
    err = exc.value
    assert err.status == status and err.title and err.detail
    assert err.problem["status"] == status
    return err


def test_health_ready_metrics_and_openapi(client: ResonanceClient) -> None:
    assert isinstance(client.healthz(), Health) and client.healthz().status == "ok"
    ready = client.readyz()
    assert isinstance(ready, Readiness) and ready.status == "ready" and ready.database
    assert "resonance" in client.metrics()
    assert "createAsset" in {op.get("operationId") for path in client.openapi()["paths"].values()
                             for op in path.values() if isinstance(op, dict)}


def test_systems(client: ResonanceClient) -> None:
    created = client.create_system(steam_turbine())
    assert isinstance(created, SystemCreated) and created.units > 0
    listed = client.list_systems(limit=100)
    assert isinstance(listed, SystemsPublic) and created.id in {s.id for s in listed.items}
    shown = client.read_system(created.id)
    assert isinstance(shown, SystemPublic) and shown.name == created.name
    coupling = client.read_system_coupling(created.id)
    assert isinstance(coupling, CouplingPublic) and len(coupling.units) == created.units
    graph = client.read_system_graph(created.id)
    assert isinstance(graph, GraphPublic) and graph.nodes
    assert client.read_system_graph(created.id, "dot").lstrip().startswith(("digraph", "strict"))
    assert "<graphml" in client.read_system_graph(created.id, "graphml")
    units = [u.id for u in coupling.units][:2]
    alloc = client.read_system_allocation(created.id, 1000, units)
    assert isinstance(alloc, AllocationPublic) and sum(alloc.allocation.values()) == 1000
    xfmv = client.export_system(created.id)
    assert xfmv.lstrip().startswith(b"<?xml")
    again = client.import_system(xfmv, {"name": "re-imported"})
    assert isinstance(again, SystemImported) and again.name == "re-imported" and again.units == created.units
    raw = client.import_system(xfmv)
    assert isinstance(raw, SystemImported)
    for sid in (again.id, raw.id):
        client.delete_system(sid)
    with pytest.raises(ResonanceError) as exc:
        client.read_system(again.id)
    _problem(exc, 404)


def test_system_problems(client: ResonanceClient) -> None:
    with pytest.raises(ResonanceError) as exc:
        client.create_system({"name": "broken", "units": [{"id": "u1"}, {"id": "u1"}]})
    err = _problem(exc, 422)
    assert err.errors and all("loc" in e and "msg" in e for e in err.errors)
    with pytest.raises(ResonanceError) as exc:
        client.import_system(b"<not xml")
    _problem(exc, 422)
    for call in (lambda: client.read_system_coupling(MISSING), lambda: client.read_system_graph(MISSING),
                 lambda: client.read_system_allocation(MISSING, 10), lambda: client.export_system(MISSING),
                 lambda: client.delete_system(MISSING)):
        with pytest.raises(ResonanceError) as exc:
            call()
        _problem(exc, 404)
    with pytest.raises(ResonanceError) as exc:
        client.list_systems(limit=0)
    _problem(exc, 422)


def test_system_used_by_an_asset_is_a_409(client: ResonanceClient) -> None:
    sid = client.create_system(chain_system("chain-used")).id
    client.create_asset({**asset_body("bound", n_particles=200), "system_id": sid})
    with pytest.raises(ResonanceError) as exc:
        client.delete_system(sid)
    assert _problem(exc, 409).is_conflict


def test_assets_and_their_reads(client: ResonanceClient) -> None:
    asset = client.create_asset(asset_body("reads", n_particles=200))
    assert isinstance(asset, AssetPublic) and asset.components[0].n_particles == 200
    assert asset.id in {a.id for a in client.list_assets(limit=1000).items}
    assert isinstance(client.list_assets(), AssetsPublic)
    assert client.read_asset(asset.id) == asset
    applied = client.post_measurements(asset.id, [MeasurementIn(**m) for m in plate_measurements(6)])
    assert isinstance(applied, MeasurementsApplied) and (applied.applied, applied.duplicates) == (6, 0)
    state = client.read_asset_state(asset.id)
    assert isinstance(state, AssetState) and state.components[0].cycles == 600
    rul = client.read_asset_rul(asset.id, quantiles=[0.1, 0.5, 0.9], horizon_cycles=1e6)
    assert isinstance(rul, AssetRul) and set(rul.system.rul_cycles.quantiles) == {"0.1", "0.5", "0.9"}
    assert client.read_asset_rul(asset.id, component="c1", mode="stochastic").components[0].id == "c1"
    history = client.read_asset_history(asset.id, component="c1", limit=3)
    assert isinstance(history, HistoryPublic) and (len(history.items), history.total) == (3, 6)
    replayed = client.replay_asset(asset.id)
    assert replayed == state  # same seed, same measurements: the same numbers
    record = client.create_asset(asset_body("record", n_particles=200, labels=["test-record", "sync-labels"]))
    assert record.labels == ["sync-labels", "test-record"] and client.read_asset(record.id).labels == record.labels
    both = client.read_assets_summary(label=["sync-labels"])
    assert [i.asset_id for i in both.items] == [record.id] and both.items[0].labels == record.labels
    kept = client.read_assets_summary(exclude_label=["test-record"], limit=1000)
    assert record.id not in {i.asset_id for i in kept.items} and asset.id in {i.asset_id for i in kept.items}
    assert kept.excluded >= 1
    assert client.read_assets_summary(horizon_cycles=5e3, limit=1000).total == kept.total + kept.excluded
    relabelled = client.change_asset(record.id, ["sync-labels"])
    assert relabelled.labels == ["sync-labels"] and client.read_asset(record.id).labels == ["sync-labels"]
    with pytest.raises(ResonanceError) as exc:
        client.change_asset(record.id, ["sync-labels", "sync-labels"])
    assert _problem(exc, 422).errors[0]["loc"][:2] == ["body", "labels"]
    with pytest.raises(ResonanceError) as exc:
        client.change_asset(MISSING, [])
    _problem(exc, 404)
    client.delete_asset(record.id)
    client.delete_asset(asset.id)
    with pytest.raises(ResonanceError) as exc:
        client.read_asset(asset.id)
    _problem(exc, 404)


def test_asset_problems(client: ResonanceClient) -> None:
    with pytest.raises(ResonanceError) as exc:
        client.create_asset({"name": "no components", "components": []})
    assert _problem(exc, 422).errors[0]["loc"][:2] == ["body", "components"]
    for call in (lambda: client.read_asset_state(MISSING), lambda: client.read_asset_rul(MISSING),
                 lambda: client.read_asset_history(MISSING), lambda: client.replay_asset(MISSING),
                 lambda: client.delete_asset(MISSING), lambda: client.list_measurements(MISSING),
                 lambda: client.list_measurement_changes(MISSING), lambda: client.retract_measurement(MISSING, 1),
                 lambda: client.post_measurements(MISSING, plate_measurements(1))):
        with pytest.raises(ResonanceError) as exc:
            call()
        _problem(exc, 404)
    aid = client.create_asset(asset_body("rul-bad", n_particles=200)).id
    with pytest.raises(ResonanceError) as exc:
        client.read_asset_rul(aid, quantiles="0.5,2")
    assert _problem(exc, 422).errors[0]["loc"] == ["query", "quantiles"]


def test_measurements_duplicates_conflicts_refusals_and_changes(client: ResonanceClient) -> None:
    aid = client.create_asset(asset_body("meas", n_particles=200)).id
    batch = [{**m, "id": f"m{i}"} for i, m in enumerate(plate_measurements(5))]
    assert client.post_measurements(aid, batch).applied == 5
    again = client.post_measurements(aid, batch)
    assert (again.applied, again.duplicates) == (0, 5)
    with pytest.raises(ResonanceError) as exc:  # an older reading
        client.post_measurements(aid, [{"component": "c1", "cycles": 50, "value": 0.0101}])
    assert _problem(exc, 409).errors[0]["loc"] == ["body", "measurements", 0, "cycles"]
    with pytest.raises(ResonanceError) as exc:  # a reading in millimetres
        client.post_measurements(aid, [{"component": "c1", "cycles": 600, "value": 13.9}])
    refused = _problem(exc, 422)
    assert refused.reading is not None and refused.reading["verdict"] == "impossible"
    assert refused.errors[0]["loc"] == ["body", "measurements", 0, "value"]
    forced = client.post_measurements(aid, [{"component": "c1", "cycles": 600, "value": 0.02, "force": True}])
    assert forced.applied == 1
    listed = client.list_measurements(aid)
    assert isinstance(listed, MeasurementsPublic) and listed.total == 6 and listed.items[-1].treatment == "forced"
    assert [m.cycles for m in client.iter_measurements(aid, page=2)] == [m.cycles for m in listed.items]
    seq = listed.items[-1].seq
    corrected = client.correct_measurement(aid, seq, value=listed.items[-2].value + 0.0002)
    assert isinstance(corrected, MeasurementChanged) and corrected.change.action == "correct"
    retracted = client.retract_measurement(aid, seq)
    assert retracted.measurement.retracted_at is not None
    with pytest.raises(ResonanceError) as exc:
        client.retract_measurement(aid, seq)
    _problem(exc, 409)
    with pytest.raises(ResonanceError) as exc:
        client.correct_measurement(aid, 10_000, value=0.01)
    _problem(exc, 404)
    changes = client.list_measurement_changes(aid)
    assert isinstance(changes, MeasurementChangesPublic) and [c.action for c in changes.items] == ["correct", "retract"]
    assert client.list_measurements(aid, include_retracted=True).total == 6
    assert client.list_measurements(aid, component="c1").total == 5


def test_a_renewal_starts_the_next_life_and_the_reads_take_it(client: ResonanceClient) -> None:
    aid = client.create_asset(asset_body("renewed", n_particles=200)).id
    client.post_measurements(aid, plate_measurements(6))  # to 600 cycles
    stored = client.renew(aid, "c1", 650.0, "repair", (ACK_A0, 0.0001), note="weld repair")
    assert isinstance(stored, RenewalStored) and stored.duplicate is False
    record = stored.record
    assert (record.kind, record.renewal, record.life, record.cycles, record.after_cycles, record.note) == (
        "renewal", "repair", 2, 650.0, 600.0, "weld repair")
    assert stored.state.life == 2 and stored.state.life_start_cycles == 650.0
    again = client.post_renewal(aid, "c1", 650.0, "repair", CrackPrior(mean=ACK_A0, sd=0.0001), note="weld repair")
    assert again.duplicate is True and again.record.record_id == record.record_id
    with pytest.raises(ResonanceError) as exc:  # other content at the same cycles
        client.renew(aid, "c1", 650.0, "replace", {"mean": ACK_A0})
    assert _problem(exc, 409).errors[0]["loc"] == ["body", "cycles"]

    # a life without readings can be taken back; the component is life 1 again
    undone = client.delete_renewal(aid, "c1", record.record_id)
    assert isinstance(undone, RenewalStored) and undone.state.life == 1
    assert client.list_renewals(aid, "c1").total == 0
    record = client.renew(aid, "c1", 650.0, "replace", (ACK_A0, 0.0001)).record
    assert (record.renewal, record.life) == ("replace", 2)

    second = [{**m, "cycles": m["cycles"] + 650.0} for m in plate_measurements(3)]
    assert client.post_measurements(aid, second).applied == 3
    lives = [m.life for m in client.list_measurements(aid).items]
    assert lives == [1] * 6 + [2] * 3
    assert client.list_measurements(aid, life=2).total == 3
    assert [m.cycles for m in client.iter_measurements(aid, page=2, life=2)] == [750.0, 850.0, 950.0]
    history = client.read_asset_history(aid, life=1)
    assert history.total == 6 and {h.life for h in history.items} == {1}
    assert client.read_asset_rul(aid).components[0].life == 2
    renewals = client.list_renewals(aid, "c1")
    assert isinstance(renewals, LifeRecordsPublic) and [r.record_id for r in renewals.items] == [record.record_id]
    assert [r.kind for r in client.list_life_records(aid, "c1").items] == ["renewal"]
    with pytest.raises(ResonanceError) as exc:  # its life has readings now
        client.delete_renewal(aid, "c1", record.record_id)
    _problem(exc, 409)
    for call in (lambda: client.list_renewals(aid, "nope"), lambda: client.list_life_records(MISSING, "c1"),
                 lambda: client.renew(MISSING, "c1", 1.0, "repair", (ACK_A0, 0.0))):
        with pytest.raises(ResonanceError) as exc:
            call()
        _problem(exc, 404)


def test_a_rebinding_re_identifies_the_asset_s_bound_components(client: ResonanceClient) -> None:
    sid = client.create_system(steam_turbine()).id
    aid = client.create_asset({
        "name": "turbine-rebound", "system_id": sid, "particle_budget": 1200, "seed": 1, "components": [
            {"id": "rotor", "unit_id": "f4", "model": plate_model(), "estimator": {"method": "coupling_aware"}},
            {"id": "tank", "unit_id": "f11", "model": plate_model(), "estimator": {"method": "coupling_aware"}}]}).id
    client.post_measurements(aid, [{**m, "component": cid} for cid in ("rotor", "tank")
                                   for m in plate_measurements(3)])
    rebound = client.rebind_component(aid, "tank", "f7")
    assert isinstance(rebound, ComponentRebound) and rebound.state.id == "tank"
    plans = {r.component: r for r in rebound.reidentified}
    assert set(plans) == {"rotor", "tank"} and plans["tank"].unit_id == "f7"
    components = {c.id: c for c in client.read_asset(aid).components}
    assert components["tank"].unit_id == "f7"
    assert components["tank"].n_particles == plans["tank"].n_particles.after == rebound.state.n_particles
    (record,) = client.list_life_records(aid, "tank").items
    assert (record.kind, record.cause, record.unit_id, record.cycles) == ("reconfiguration", "rebinding", "f7", 300.0)
    assert client.list_renewals(aid, "tank").total == 0
    unbound = client.patch_component(aid, "tank", None)
    assert {r.component: r.unit_id for r in unbound.reidentified} == {"rotor": "f4", "tank": None}
    assert {c.id: c.unit_id for c in client.read_asset(aid).components} == {"rotor": "f4", "tank": None}
    with pytest.raises(ResonanceError) as exc:
        client.rebind_component(aid, "tank", "no-such-unit")
    assert _problem(exc, 422).errors[0]["loc"] == ["body", "unit_id"]


def test_ndjson_stream_yields_estimates_and_problems(client: ResonanceClient) -> None:
    aid = client.create_asset(asset_body("ndjson", n_particles=200)).id
    readings = plate_measurements(7)
    readings.insert(3, {"component": "c1", "cycles": 10, "value": 0.0101})  # out of order: a 409 line
    items = list(client.stream_measurements(aid, readings, chunk_size=3))
    assert len(items) == 8
    assert isinstance(items[3], Problem) and items[3].status == 409
    assert all(isinstance(i, Estimate) and i.applied for k, i in enumerate(items) if k != 3)
    assert client.read_asset_state(aid).components[0].cycles == 700
    with pytest.raises(ResonanceError) as exc:
        list(client.stream_measurements(MISSING, readings[:1]))
    _problem(exc, 404)


def test_websocket_helper(client: ResonanceClient) -> None:
    aid = client.create_asset(asset_body("ws", n_particles=200)).id
    with client.websocket(aid) as ws:
        first = ws.send(plate_measurements(1)[0])
        assert isinstance(first, Estimate) and first.applied
        bad = ws.send({"component": "nope", "cycles": 1, "value": 0.01})
        assert isinstance(bad, Problem) and bad.status == 422
        assert isinstance(ws.send(plate_measurements(2)[1]), Estimate)  # the socket stays open
    assert client.read_asset_state(aid).components[0].cycles == 200


def _fleet(client: ResonanceClient, name: str) -> None:
    for k, (_, path) in enumerate(fleet_paths(3, seed=4, readings=12)):
        body = {"name": f"{name}-{k}", "seed": k, "fleet": name,
                "components": [{"id": "c1", "model": plate_model(), "estimator": {"method": "pf", "n_particles": 100}}]}
        aid = client.create_asset(body).id
        client.post_measurements(aid, [{"component": "c1", "cycles": x, "value": v} for x, v in path])


def test_fleets(client: ResonanceClient) -> None:
    _fleet(client, "client-fleet")
    fit = client.fit_fleet_prior("client-fleet", {"tune_noise": False, "cross_check": False, "min_measurements": 4})
    assert isinstance(fit, FleetFitPublic) and fit.status == "succeeded" and fit.n_components == 3
    assert client.read_fleet_prior("client-fleet").id == fit.id
    assert client.read_fleet_fit("client-fleet", fit.id) == client.wait_for_fleet_fit(fit)
    fleets = client.list_fleets()
    assert isinstance(fleets, FleetsPublic)
    assert {f.name: f.n_components for f in fleets.items}["client-fleet"] == 3
    with pytest.raises(ResonanceError) as exc:
        client.read_fleet_prior("no-such-fleet")
    _problem(exc, 404)
    with pytest.raises(ResonanceError) as exc:
        client.read_fleet_fit("client-fleet", MISSING)
    _problem(exc, 404)
    with pytest.raises(ResonanceError) as exc:
        client.fit_fleet_prior("no-such-fleet", {"tune_noise": False})
    _problem(exc, 404)


def test_base_url_and_key_from_the_environment(live: LiveServer, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RESONANCE_URL", live.url)
    monkeypatch.setenv("RESONANCE_API_KEY", "ignored-by-an-open-service")
    with ResonanceClient() as c:
        assert c.base_url == live.url and c.api_key == "ignored-by-an-open-service"
        assert c.healthz().status == "ok"
    monkeypatch.delenv("RESONANCE_URL")
    with ResonanceClient(api_key="") as c:
        assert c.base_url == "http://127.0.0.1:8000" and c.api_key == ""


@pytest.mark.slow  # starts the service as a real process
def test_keys_and_an_unauthorised_call(tmp_path) -> None:
    server = LiveServer(tmp_path, keys="acme:k-acme").start()
    try:
        with ResonanceClient(server.url, "k-acme") as c:
            aid = c.create_asset(asset_body("keyed", n_particles=200)).id
            with c.websocket(aid) as ws:
                assert isinstance(ws.send(plate_measurements(1)[0]), Estimate)
        with ResonanceClient(server.url, "wrong") as c, pytest.raises(ResonanceError) as exc:
            c.list_assets()
        _problem(exc, 401)
    finally:
        server.stop()


def test_an_unreachable_service() -> None:
    from tests.helpers import free_port

    with ResonanceClient(f"http://127.0.0.1:{free_port()}", retry=RetryPolicy(retries=2, backoff_s=0.01)) as c, \
            pytest.raises(ResonanceConnectionError) as exc:
        c.healthz()
    assert exc.value.attempts == 3


def test_the_async_client(live: LiveServer) -> None:
    async def scenario() -> dict[str, Any]:
        async with AsyncResonanceClient(live.url, retry=RetryPolicy(retries=1, backoff_s=0.05)) as c:
            out: dict[str, Any] = {"health": await c.healthz(), "ready": await c.readyz()}
            sid = (await c.create_system(chain_system("async-chain"))).id
            out["systems"] = await c.list_systems(limit=1000)
            out["coupling"] = await c.read_system_coupling(sid)
            out["graph"] = await c.read_system_graph(sid)
            out["allocation"] = await c.read_system_allocation(sid, 300)
            xfmv = await c.export_system(sid)
            out["imported"] = await c.import_system(xfmv)
            await c.delete_system(out["imported"].id)
            out["system"] = await c.read_system(sid)
            asset = await c.create_asset(asset_body("async", n_particles=200))
            out["assets"] = await c.list_assets(limit=1000)
            record = await c.create_asset(asset_body("async record", n_particles=200,
                                                     labels=["async-labels", "test-record"]))
            out["records"] = await c.read_assets_summary(label=["async-labels"])
            out["in_service"] = await c.read_assets_summary(label=["async-labels"], exclude_label=["test-record"])
            out["relabelled"] = await c.change_asset(record.id, [])
            await c.delete_asset(record.id)
            out["applied"] = await c.post_measurements(asset.id, plate_measurements(4))
            out["streamed"] = [i async for i in c.stream_measurements(asset.id, plate_measurements(6)[4:])]
            async with c.websocket(asset.id) as ws:
                out["ws"] = await ws.send(plate_measurements(7)[6])
            out["state"] = await c.read_asset_state(asset.id)
            out["rul"] = await c.read_asset_rul(asset.id, quantiles="0.5")
            out["history"] = await c.read_asset_history(asset.id)
            out["measurements"] = [m async for m in c.iter_measurements(asset.id, page=3)]
            seq = out["measurements"][-1].seq
            out["corrected"] = await c.correct_measurement(asset.id, seq, sigma_m=0.002)
            out["retracted"] = await c.retract_measurement(asset.id, seq)
            out["changes"] = await c.list_measurement_changes(asset.id)
            out["listed"] = await c.list_measurements(asset.id, include_retracted=True)
            out["replayed"] = await c.replay_asset(asset.id)
            out["renewed"] = await c.renew(asset.id, "c1", 800.0, "replace", (ACK_A0, 0.0001))
            out["renewals"] = await c.list_renewals(asset.id, "c1")
            out["life_records"] = await c.list_life_records(asset.id, "c1")
            out["life_1"] = await c.list_measurements(asset.id, life=1)
            out["life_2_history"] = await c.read_asset_history(asset.id, life=2)
            out["unrenewed"] = await c.delete_renewal(asset.id, "c1", out["renewed"].record.record_id)
            try:
                await c.rebind_component(asset.id, "c1", "f1")  # the asset names no system
            except ResonanceError as exc:
                out["rebind_422"] = exc.status
            out["read"] = await c.read_asset(asset.id)
            out["fleets"] = await c.list_fleets()
            try:
                await c.read_fleet_prior("async-none")
            except ResonanceError as exc:
                out["fleet_404"] = exc.status
            try:
                await c.post_measurements(asset.id, [{"component": "c1", "cycles": 1, "value": 0.01}])
            except ResonanceError as exc:
                out["conflict"] = exc.status
            await c.delete_asset(asset.id)
            out["metrics"] = await c.metrics()
            out["openapi"] = await c.openapi()
            return out

    out = asyncio.run(scenario())
    assert out["health"].status == "ok" and out["ready"].status == "ready"
    assert isinstance(out["coupling"], CouplingPublic) and isinstance(out["graph"], GraphPublic)
    assert sum(out["allocation"].allocation.values()) == 300 and out["system"].name == "async-chain"
    assert [i.labels for i in out["records"].items] == [["async-labels", "test-record"]]
    assert out["relabelled"].labels == []
    assert (out["in_service"].total, out["in_service"].excluded) == (0, out["records"].excluded + 1)
    assert out["applied"].applied == 4 and all(isinstance(i, Estimate) for i in out["streamed"])
    assert isinstance(out["ws"], Estimate) and out["state"].components[0].cycles == 700
    assert out["history"].total == 7 and len(out["measurements"]) == 7
    assert out["retracted"].measurement.retracted_at is not None and out["changes"].total == 2
    assert out["listed"].total == 7 and out["replayed"].components[0].cycles == 600
    assert isinstance(out["fleets"], FleetsPublic) and out["fleet_404"] == 404 and out["conflict"] == 409
    assert "resonance" in out["metrics"] and "paths" in out["openapi"]
    assert isinstance(out["rul"], AssetRul) and isinstance(out["read"], AssetPublic)
    assert out["renewed"].state.life == 2 and out["renewals"].total == out["life_records"].total == 1
    assert out["life_1"].total == 6 and out["life_2_history"].total == 0
    assert out["unrenewed"].state.life == 1 and out["rebind_422"] == 422
