"""Explicit means sent: a typed body sends only the fields its caller set, so it means what the dict means.

A component that copies its noise levels and estimator settings from a fleet must not receive
the models' defaults (``process_noise`` 0.05, ``liu_west`` "marginal") as if they were chosen:
the service takes every field present as explicit (docs/fleets.md).
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from typing import Any

import httpx
import pytest

from app.client import NO_RETRIES, AsyncResonanceClient, ResonanceClient
from app.client import models as m
from tests.factories import plate_model

#: a fleet member: its prior's Paris part, its noise levels and its estimator settings are the fleet's
FROM_FLEET = {
    "name": "member-4", "seed": 4, "fleet": "hp-rotors",
    "components": [{"id": "rotor",
                    "model": {**plate_model(), "prior": {"crack_m": {"mean": 0.01, "sd": 0.0},
                                                         "from_fleet": "hp-rotors"}},
                    "estimator": {"method": "pf", "n_particles": 500}}],
}


class Capture:
    """A MockTransport handler keeping every request body, answering one fixed JSON body."""

    def __init__(self, answer: Any = None, status: int = 200) -> None:
        self.bodies: list[Any] = []
        self.answer, self.status = answer, status

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.bodies.append(json.loads(request.content) if request.content else None)
        return httpx.Response(self.status, json=self.answer)


def _sent(call: Callable[[ResonanceClient], Any], answer: Any = None) -> Any:
    capture = Capture(answer, 418)
    with ResonanceClient("http://svc", transport=httpx.MockTransport(capture), retry=NO_RETRIES) as client:
        try:
            call(client)
        except Exception:  # noqa: BLE001 - the 418 is expected: only the request matters here
            pass
    (body,) = capture.bodies
    return body


def test_a_typed_asset_body_sends_what_the_dict_sends() -> None:
    typed = m.AssetCreate.model_validate(FROM_FLEET)
    as_dict = _sent(lambda c: c.create_asset(FROM_FLEET))
    as_model = _sent(lambda c: c.create_asset(typed))
    assert as_model == as_dict == FROM_FLEET
    estimator = as_model["components"][0]["estimator"]
    assert "process_noise" not in estimator and "liu_west" not in estimator
    assert "measurement_noise_m" in as_model["components"][0]["model"]  # set by the caller: sent


def test_a_model_built_field_by_field_sends_only_those_fields() -> None:
    estimator = m.EstimatorConfig(method="pf", n_particles=500)
    component = m.ComponentCreate(id="rotor", model=m.ModelIn.model_validate(FROM_FLEET["components"][0]["model"]),
                                  estimator=estimator)
    body = m.AssetCreate(name="member-4", seed=4, fleet="hp-rotors", components=[component])
    assert _sent(lambda c: c.create_asset(body)) == FROM_FLEET


def test_a_default_set_on_purpose_is_sent() -> None:
    body = m.AssetCreate.model_validate({**FROM_FLEET, "components": [
        {**FROM_FLEET["components"][0], "estimator": {"method": "pf", "liu_west": "marginal"}}]})
    assert _sent(lambda c: c.create_asset(body))["components"][0]["estimator"] == {"method": "pf",
                                                                                   "liu_west": "marginal"}


@pytest.mark.parametrize(("call", "typed", "raw"), [
    ("create_alert_rule", m.AlertRuleIn,
     {"asset_id": "a1", "condition": {"crack_mean_m": {"at_least": 0.02}}}),
    ("create_webhook", m.WebhookIn, {"url": "http://127.0.0.1:9000/hook", "secret": "s" * 16}),
    ("fit_fleet_prior", m.FleetSettings, {"tune_noise": False}),
])
def test_other_bodies_send_only_what_was_set(call: str, typed: type, raw: dict[str, Any]) -> None:
    first: tuple[Any, ...] = ("rotors",) if call == "fit_fleet_prior" else ()
    model = typed.model_validate(raw)
    assert _sent(lambda c: getattr(c, call)(*first, model)) == _sent(lambda c: getattr(c, call)(*first, raw)) == raw


def test_a_measurement_sends_only_what_was_set_and_a_dict_is_sent_as_given() -> None:
    reading = {"component": "c1", "cycles": 100.0, "value": 0.0101, "id": "r1"}
    typed = _sent(lambda c: c.post_measurements("a", [m.MeasurementIn.model_validate(reading)]))
    assert typed == _sent(lambda c: c.post_measurements("a", [reading])) == {"measurements": [reading]}
    odd = {"component": "c1", "cycles": 100.0, "value": 0.0101, "force": False, "note": "kept"}
    assert _sent(lambda c: c.post_measurements("a", [odd])) == {"measurements": [odd]}


def test_a_correction_sends_the_fields_given_and_needs_one() -> None:
    assert _sent(lambda c: c.correct_measurement("a", 3, value=0.012)) == {"value": 0.012}
    assert _sent(lambda c: c.correct_measurement("a", 3, sigma_m=0.002, force=True)) == {"sigma_m": 0.002,
                                                                                        "force": True}
    with ResonanceClient("http://svc", transport=httpx.MockTransport(Capture())) as client, \
            pytest.raises(ValueError, match="value, a sigma_m or both"):
        client.correct_measurement("a", 3)


def test_the_async_client_sends_the_same_body() -> None:
    capture = Capture({}, 418)

    async def run() -> None:
        async with AsyncResonanceClient("http://svc", transport=httpx.MockTransport(capture),
                                        retry=NO_RETRIES) as client:
            for body in (FROM_FLEET, m.AssetCreate.model_validate(FROM_FLEET)):
                try:
                    await client.create_asset(body)
                except Exception:  # noqa: BLE001 - the 418 is expected
                    pass

    asyncio.run(run())
    assert capture.bodies == [FROM_FLEET, FROM_FLEET]


# --- load records and forecasts (SPEC §7) -----------------------------------------------------------

RECORDS = [{"component": "rotor", "cycles": 20000.0, "load": {"delta_p_n": 13200.0}, "id": "hist-2026-q3"},
           {"component": "rotor", "cycles": 26000.0, "load": {"delta_p_n": 13200.0}, "stress_ratio": 0.1}]
DUTY = [{"cycles": 10000.0, "load": {"delta_p_n": 13200.0}},
        {"spectrum": [{"share": 0.8, "load": {"delta_p_n": 12000.0}},
                      {"share": 0.2, "load": {"delta_p_n": 15000.0}}]}]


def test_typed_load_records_send_what_the_dicts_send() -> None:
    as_dict = _sent(lambda c: c.post_loads("a", RECORDS))
    validated = _sent(lambda c: c.post_loads("a", [m.LoadRecordIn.model_validate(r) for r in RECORDS]))
    built = [m.LoadRecordIn(component="rotor", cycles=20000.0, load=m.LoadConfig(delta_p_n=13200.0), id="hist-2026-q3"),
             m.LoadRecordIn(component="rotor", cycles=26000.0, load=m.LoadConfig(delta_p_n=13200.0), stress_ratio=0.1)]
    assert _sent(lambda c: c.post_loads("a", built)) == validated == as_dict == {"loads": RECORDS}
    # the model's unset fields (the other kind of load, stress_ratio, id) are not sent as nulls
    assert "delta_sigma_mpa" not in validated["loads"][0]["load"] and "stress_ratio" not in validated["loads"][0]
    assert "id" not in validated["loads"][1]


def test_a_typed_forecast_sends_what_the_dict_sends_and_none_of_the_defaults() -> None:
    typed = [m.DutyBlockIn.model_validate(b) for b in DUTY]
    built = [m.DutyBlockIn(cycles=10000.0, load=m.LoadConfig(delta_p_n=13200.0)),
             m.DutyBlockIn(spectrum=[m.SpectrumEntry(share=0.8, load=m.LoadConfig(delta_p_n=12000.0)),
                                     m.SpectrumEntry(share=0.2, load=m.LoadConfig(delta_p_n=15000.0))])]
    as_dict = _sent(lambda c: c.post_forecast("a", DUTY))
    assert _sent(lambda c: c.post_forecast("a", typed)) == _sent(lambda c: c.forecast("a", built)) == as_dict
    # ForecastIn's defaults (quantiles 0.05, 0.5, 0.95; mode quadrature) stay the service's
    assert as_dict == {"future_duty": DUTY}
    given = _sent(lambda c: c.post_forecast("a", typed, quantiles="0.1,0.9", horizon_cycles=5e4,
                                            component="rotor", mode="stochastic"))
    assert given == {"future_duty": DUTY, "quantiles": [0.1, 0.9], "horizon_cycles": 5e4, "component": "rotor",
                     "mode": "stochastic"}
    assert _sent(lambda c: c.post_forecast("a", DUTY, quantiles=[0.5]))["quantiles"] == [0.5]


def test_a_load_patch_sends_the_fields_given_and_needs_one() -> None:
    assert _sent(lambda c: c.patch_load("a", 4, cycles=21000.0)) == {"cycles": 21000.0}
    assert (_sent(lambda c: c.patch_load("a", 4, load=m.LoadConfig(delta_p_n=12600.0), stress_ratio=0.0))
            == _sent(lambda c: c.patch_load("a", 4, load={"delta_p_n": 12600.0}, stress_ratio=0.0))
            == {"load": {"delta_p_n": 12600.0}, "stress_ratio": 0.0})
    with ResonanceClient("http://svc", transport=httpx.MockTransport(Capture())) as client, \
            pytest.raises(ValueError, match="cycles, a load, a stress_ratio"):
        client.patch_load("a", 4)


def test_a_list_body_item_that_is_neither_a_mapping_nor_a_model_is_refused_before_sending() -> None:
    capture = Capture()
    with ResonanceClient("http://svc", transport=httpx.MockTransport(capture)) as client:
        with pytest.raises(TypeError, match="a duty block is a mapping"):
            client.post_forecast("a", {"future_duty": DUTY})  # the body, not its list
        with pytest.raises(TypeError, match="a load record is a mapping"):
            client.post_loads("a", ["rotor,100,delta_p_n,13200"])
    assert capture.bodies == []


def test_the_async_client_sends_the_same_load_and_forecast_bodies() -> None:
    capture = Capture({}, 418)

    async def run() -> None:
        async with AsyncResonanceClient("http://svc", transport=httpx.MockTransport(capture),
                                        retry=NO_RETRIES) as client:
            for call in (lambda: client.post_loads("a", [m.LoadRecordIn.model_validate(r) for r in RECORDS]),
                         lambda: client.forecast("a", [m.DutyBlockIn.model_validate(b) for b in DUTY]),
                         lambda: client.patch_load("a", 4, load=m.LoadConfig(delta_p_n=12600.0))):
                try:
                    await call()
                except Exception:  # noqa: BLE001 - the 418 is expected
                    pass

    asyncio.run(run())
    assert capture.bodies == [{"loads": RECORDS}, {"future_duty": DUTY}, {"load": {"delta_p_n": 12600.0}}]


# --- renewals, rebinding and lives (SPEC §8) -----------------------------------------------------------

RENEWAL = {"cycles": 1050.0, "kind": "repair", "crack_m": {"mean": 0.001, "sd": 0.0001}}


def test_a_renewal_sends_its_crack_as_given_and_the_note_only_when_given() -> None:
    as_tuple = _sent(lambda c: c.renew("a", "c1", 1050.0, "repair", (0.001, 0.0001)))
    as_dict = _sent(lambda c: c.renew("a", "c1", 1050.0, "repair", {"mean": 0.001, "sd": 0.0001}))
    as_model = _sent(lambda c: c.post_renewal("a", "c1", 1050.0, "repair", m.CrackPrior(mean=0.001, sd=0.0001)))
    assert as_tuple == as_dict == as_model == RENEWAL
    # a model's unset sd, or a tuple's None, is the service's default (0), not sent
    only_mean = {**RENEWAL, "kind": "replace", "crack_m": {"mean": 0.002}}
    assert (_sent(lambda c: c.renew("a", "c1", 1050.0, "replace", m.CrackPrior(mean=0.002)))
            == _sent(lambda c: c.renew("a", "c1", 1050.0, "replace", (0.002, None))) == only_mean)
    assert _sent(lambda c: c.renew("a", "c1", 1050.0, "repair", (0.001, 0.0001), note="weld")) == {
        **RENEWAL, "note": "weld"}


def test_a_crack_that_is_not_a_pair_a_mapping_or_a_model_is_refused_before_sending() -> None:
    capture = Capture()
    with ResonanceClient("http://svc", transport=httpx.MockTransport(capture)) as client:
        with pytest.raises(TypeError, match=r"\(mean, sd\) in metres"):
            client.renew("a", "c1", 1050.0, "repair", (0.001,))  # type: ignore[arg-type]
        with pytest.raises(TypeError, match="crack"):
            client.renew("a", "c1", 1050.0, "repair", 0.001)  # type: ignore[arg-type]
    assert capture.bodies == []


def test_a_rebinding_always_sends_the_unit_and_the_system_only_when_given() -> None:
    assert _sent(lambda c: c.rebind_component("a", "tank", "f7")) == {"unit_id": "f7"}
    assert _sent(lambda c: c.patch_component("a", "tank", None)) == {"unit_id": None}
    assert _sent(lambda c: c.rebind_component("a", "tank", "f7", system_id="sys-2")) == {"unit_id": "f7",
                                                                                      "system_id": "sys-2"}


def test_which_component_calls_are_retried() -> None:
    from app.client import _endpoints as core

    # the same renewal again is a duplicate: safe; a PATCH and a DELETE are not repeated
    assert core.post_renewal("a", "c1", 1.0, "repair", (0.001, 0.0)).idempotent
    assert not core.patch_component("a", "c1", "f7").idempotent
    assert not core.delete_renewal("a", "c1", 3).idempotent
    assert core.list_renewals("a", "c1").idempotent and core.list_life_records("a", "c1").idempotent
    assert core.patch_component("a/b", "c 1", None).path == "/v1/assets/a%2Fb/components/c%201"


def test_life_is_sent_only_when_given() -> None:
    seen: list[httpx.Request] = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        return httpx.Response(200, json={"items": [], "total": 0})

    with ResonanceClient("http://svc", transport=httpx.MockTransport(handler), retry=NO_RETRIES) as client:
        client.list_measurements("a", life=2)
        client.read_asset_history("a", "c1", life=1)
        list(client.iter_measurements("a", page=10, life=3))
        client.list_measurements("a")
        client.read_asset_history("a")
    assert [dict(r.url.params) for r in seen] == [
        {"life": "2", "limit": "100", "offset": "0"}, {"component": "c1", "life": "1", "limit": "1000", "offset": "0"},
        {"life": "3", "limit": "10", "offset": "0"}, {"limit": "100", "offset": "0"},
        {"limit": "1000", "offset": "0"}]


def test_the_async_client_sends_the_same_renewal_rebinding_and_life() -> None:
    capture = Capture({}, 418)
    urls: list[httpx.URL] = []

    def handler(request: httpx.Request) -> httpx.Response:
        urls.append(request.url)
        return capture(request)

    async def run() -> None:
        async with AsyncResonanceClient("http://svc", transport=httpx.MockTransport(handler),
                                        retry=NO_RETRIES) as client:
            for call in (lambda: client.renew("a", "c1", 1050.0, "repair", m.CrackPrior(mean=0.001, sd=0.0001)),
                         lambda: client.rebind_component("a", "tank", None, "sys-2"),
                         lambda: client.list_measurements("a", life=2)):
                try:
                    await call()
                except Exception:  # noqa: BLE001 - the 418 is expected
                    pass

    asyncio.run(run())
    assert capture.bodies == [RENEWAL, {"unit_id": None, "system_id": "sys-2"}, None]
    assert urls[2].params["life"] == "2"
