"""Load records, the clock and forecasts through ``ResonanceClient`` and ``AsyncResonanceClient``
against a live service on loopback (SPEC §7; docs/duty.md)."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

from app.client import AsyncResonanceClient, ResonanceClient, ResonanceError, RetryPolicy
from app.client.models import (
    AssetRul,
    DutyBlockIn,
    LoadConfig,
    LoadRecordIn,
    LoadRecordPublic,
    LoadRecordsPublic,
    LoadsApplied,
)
from tests.factories import ACK_DELTA_SIGMA, asset_body, plate_measurements
from tests.processes import LiveServer

MISSING = "00000000-0000-0000-0000-000000000000"
HIGHER = ACK_DELTA_SIGMA * 1.2  # 90 MPa


def _asset(client: ResonanceClient, name: str, readings: int = 6) -> str:
    aid = client.create_asset(asset_body(name, n_particles=200)).id
    client.post_measurements(aid, plate_measurements(readings))  # every 100 cycles to 600
    return aid


def _problem(exc: pytest.ExceptionInfo[ResonanceError], status: int) -> ResonanceError:
    err = exc.value
    assert err.status == status and err.title and err.detail
    return err


def test_load_records_move_the_clock_replay_late_ones_and_change_by_record_id(client: ResonanceClient) -> None:
    aid = _asset(client, "loads")
    records = [LoadRecordIn(component="c1", cycles=450.0, load=LoadConfig(delta_sigma_mpa=HIGHER), id="h1"),
               LoadRecordIn(component="c1", cycles=800.0, load=LoadConfig(delta_sigma_mpa=HIGHER), stress_ratio=0.1)]
    applied = client.post_loads(aid, records)
    assert isinstance(applied, LoadsApplied) and (applied.applied, applied.duplicates) == (2, 0)
    assert applied.replayed == ["c1"]  # 450 lies before the last reading, at 600
    (state,) = applied.state.components
    assert (state.cycles, state.as_of_cycles) == (600, 800)  # the posterior at 600, the clock at 800
    again = client.post_loads(aid, [r.model_dump(exclude_unset=True) for r in records])
    assert (again.applied, again.duplicates, again.replayed) == (0, 2, [])

    listed = client.list_loads(aid)
    assert isinstance(listed, LoadRecordsPublic) and listed.total == 2
    first, second = listed.items
    assert (first.cycles, first.id, first.load, first.stress_ratio) == (450, "h1", {"delta_sigma_mpa": HIGHER}, None)
    assert (second.cycles, second.id, second.stress_ratio) == (800, None, 0.1)
    paged = list(client.iter_loads(aid, page=1))
    assert all(isinstance(r, LoadRecordPublic) for r in paged) and paged == listed.items
    assert client.list_loads(aid, component="c1", limit=1, offset=1).items == [second]

    patched = client.patch_load(aid, second.record_id, cycles=900.0)
    assert (patched.applied, patched.replayed) == (1, [])  # after the last reading: no replay
    assert patched.state.components[0].as_of_cycles == 900
    rul = client.read_asset_rul(aid)
    (block,) = rul.components
    assert block.as_of_cycles == 900 and block.assumed_duty is not None
    assert [(d.cycles, d.load) for d in block.assumed_duty] == [(None, {"delta_sigma_mpa": HIGHER})]

    removed = client.delete_load(aid, first.record_id)
    assert (removed.applied, removed.replayed) == (1, ["c1"])
    assert [r.cycles for r in client.list_loads(aid).items] == [900]


def test_load_record_problems(client: ResonanceClient) -> None:
    aid = _asset(client, "load-problems")
    with pytest.raises(ResonanceError) as exc:  # the plate takes a stress range: nothing of the batch stored
        client.post_loads(aid, [{"component": "c1", "cycles": 700.0, "load": {"delta_sigma_mpa": HIGHER}},
                                {"component": "c1", "cycles": 800.0, "load": {"delta_p_n": 1000.0}}])
    assert _problem(exc, 422).errors[0]["loc"] == ["body", "loads", 1, "load"]
    assert client.list_loads(aid).total == 0
    with pytest.raises(ResonanceError) as exc:
        client.post_loads(aid, [{"component": "nope", "cycles": 700.0, "load": {"delta_sigma_mpa": HIGHER}}])
    assert _problem(exc, 422).errors[0]["loc"] == ["body", "loads", 0, "component"]
    client.post_loads(aid, [{"component": "c1", "cycles": 700.0, "load": {"delta_sigma_mpa": HIGHER}}])
    with pytest.raises(ResonanceError) as exc:  # another load at the same cycles: PATCH it instead
        client.post_loads(aid, [{"component": "c1", "cycles": 700.0, "load": {"delta_sigma_mpa": 80.0}}])
    assert _problem(exc, 409).is_conflict
    with pytest.raises(ResonanceError) as exc:
        client.list_loads(aid, component="nope")
    assert _problem(exc, 422).errors[0]["loc"] == ["query", "component"]
    for call in (lambda: client.delete_load(aid, 10_000), lambda: client.patch_load(aid, 10_000, stress_ratio=0.2),
                 lambda: client.list_loads(MISSING),
                 lambda: client.post_loads(MISSING, [{"component": "c1", "cycles": 1.0,
                                                      "load": {"delta_sigma_mpa": 80.0}}])):
        with pytest.raises(ResonanceError) as exc:
            call()
        _problem(exc, 404)
    with pytest.raises(ValueError, match="gives cycles, a load"):
        client.patch_load(aid, 1)


def test_a_forecast_is_the_rul_under_the_duty_given(client: ResonanceClient) -> None:
    aid = _asset(client, "forecast")
    duty = [DutyBlockIn(cycles=1000.0, load=LoadConfig(delta_sigma_mpa=80.0)),
            {"spectrum": [{"share": 0.8, "load": {"delta_sigma_mpa": 75.0}},
                          {"share": 0.2, "load": {"delta_sigma_mpa": 90.0}}]}]
    forecast = client.post_forecast(aid, duty, quantiles=[0.1, 0.5, 0.9], horizon_cycles=1e5)
    assert isinstance(forecast, AssetRul) and set(forecast.system.rul_cycles.quantiles) == {"0.1", "0.5", "0.9"}
    (block,) = forecast.components
    assert block.as_of_cycles == 600 and block.assumed_duty is not None
    assert [(d.cycles, d.load) for d in block.assumed_duty] == [(1000, {"delta_sigma_mpa": 80.0}), (None, None)]
    assert [(e.share, e.load) for e in block.assumed_duty[1].spectrum or []] == [
        (0.8, {"delta_sigma_mpa": 75.0}), (0.2, {"delta_sigma_mpa": 90.0})]
    assert forecast.system.assumed_duty == block.assumed_duty  # one duty for every component

    # the duty GET /rul assumes (the latest load until failure), asked for: the same RUL
    plain = client.read_asset_rul(aid)
    same = client.forecast(aid, [{"load": {"delta_sigma_mpa": ACK_DELTA_SIGMA}}])
    assert plain.system.assumed_duty is None and same.system.assumed_duty is not None
    assert same.components == plain.components
    assert same.system.rul_cycles == plain.system.rul_cycles
    heavier = client.forecast(aid, [{"load": {"delta_sigma_mpa": HIGHER}}])
    assert heavier.system.rul_cycles.median < plain.system.rul_cycles.median
    assert client.list_loads(aid).total == 0  # a forecast stores nothing

    with pytest.raises(ResonanceError) as exc:  # only the last block may be open-ended
        client.forecast(aid, [{"load": {"delta_sigma_mpa": 80.0}}, {"cycles": 10.0, "load": {"delta_sigma_mpa": 80.0}}])
    err = _problem(exc, 422)
    assert err.errors[0]["loc"] == ["body", "future_duty"] and "future_duty[0].cycles" in err.detail
    with pytest.raises(ResonanceError) as exc:
        client.forecast(MISSING, [{"load": {"delta_sigma_mpa": 80.0}}])
    _problem(exc, 404)


def test_the_async_client_with_loads_and_forecasts(live: LiveServer, client: ResonanceClient) -> None:
    aid = _asset(client, "async-loads")

    async def scenario() -> dict[str, Any]:
        async with AsyncResonanceClient(live.url, retry=RetryPolicy(retries=1, backoff_s=0.05)) as c:
            out: dict[str, Any] = {}
            out["posted"] = await c.post_loads(aid, [
                LoadRecordIn(component="c1", cycles=450.0, load=LoadConfig(delta_sigma_mpa=HIGHER), id="a1"),
                {"component": "c1", "cycles": 800.0, "load": {"delta_sigma_mpa": HIGHER}}])
            out["listed"] = await c.list_loads(aid, component="c1")
            out["paged"] = [r async for r in c.iter_loads(aid, page=1)]
            record = out["listed"].items[1].record_id
            out["patched"] = await c.patch_load(aid, record, load=LoadConfig(delta_sigma_mpa=80.0))
            out["forecast"] = await c.post_forecast(aid, [{"load": {"delta_sigma_mpa": 80.0}}], quantiles="0.5")
            out["alias"] = await c.forecast(aid, [{"load": {"delta_sigma_mpa": 80.0}}], quantiles="0.5")
            out["rul"] = await c.read_asset_rul(aid, quantiles="0.5")
            out["deleted"] = await c.delete_load(aid, record)
            try:
                await c.delete_load(aid, record)
            except ResonanceError as exc:
                out["gone"] = exc.status
            return out

    out = asyncio.run(scenario())
    assert (out["posted"].applied, out["posted"].replayed) == (2, ["c1"])
    assert out["listed"].total == 2 and out["paged"] == out["listed"].items
    assert out["patched"].replayed == [] and out["patched"].state.components[0].as_of_cycles == 800
    # the patched record's load is the latest: GET /rul assumes it, as the forecast of it does
    assert out["forecast"].components == out["alias"].components == out["rul"].components
    assert out["deleted"].state.components[0].as_of_cycles == 600 and out["gone"] == 404
