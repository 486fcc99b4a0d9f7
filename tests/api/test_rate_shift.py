"""Undeclared shifts over HTTP: ``estimator.shift`` on, its ``rate_shift`` events in the history, alert
rules and the feed (docs/estimation.md "Undeclared shifts")."""

from __future__ import annotations

import pytest

from app.estimation.config import ModelConfig
from app.estimation.paris import ParisModel
from bench.common import DELTA_SIGMA
from bench.undeclared_shifts import SCENARIOS, model_dict, simulate
from tests.helpers import assert_problem

SEED = 77
#: "−30 % at 45 %" and "constant" in the bench's scenarios: falls are detected within a few readings
DOWN, CONSTANT = 5, 0
RATIO = 0.7


@pytest.fixture(scope="module")
def stepped():
    """A −30 % undeclared load step at 45 % of life on the bench's plate, and a constant-load path."""
    plate = ParisModel(ModelConfig.model_validate(model_dict()))
    assert SCENARIOS[DOWN].ratio == RATIO and not SCENARIOS[CONSTANT].changes
    return (simulate(SCENARIOS[DOWN], DOWN, 0, plate, SEED),
            simulate(SCENARIOS[CONSTANT], CONSTANT, 0, plate, SEED))


def _asset(client, shift: dict | None = None) -> str:
    estimator = {"method": "coupling_aware", "n_particles": 1000, "outliers": "accept"}
    if shift is not None:
        estimator["shift"] = shift
    r = client.post("/v1/assets", json={"name": "plate", "seed": 3, "components": [
        {"id": "c1", "model": model_dict(), "estimator": estimator}]})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _readings(path, upto: int | None = None) -> list[dict]:
    return [{"component": "c1", "cycles": float(c), "value": float(y)}
            for c, y in list(zip(path.cycles, path.measured, strict=True))[:upto]]


def _events(client) -> list[dict]:
    return client.get("/v1/events", params={"limit": 500}).json()["items"]


def test_a_detected_shift_is_in_the_history_the_state_and_an_alert(client, stepped):
    path, _ = stepped
    aid = _asset(client, {})
    rule = client.post("/v1/alert-rules", json={"asset_id": aid, "condition": {"engine_event": "rate_shift"}})
    assert rule.status_code == 201, rule.text
    first = path.first_after
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": _readings(path, first + 8)})
    assert r.status_code == 200, r.text
    history = client.get(f"/v1/assets/{aid}/history").json()["items"]
    detected = [h for h in history if h["rate_shift"] is not None]
    assert detected, "the step must be detected within 8 readings for this test to mean anything"
    shift = detected[0]["rate_shift"]
    assert shift["direction"] == "down" and shift["ratio"] < 1 and shift["cycles"] == detected[0]["cycles"]
    assert path.cycles[first] <= shift["cycles"]
    assert all(h["rate_shift"] is None for h in history if h["cycles"] < path.cycles[first])
    state = client.get(f"/v1/assets/{aid}/state").json()["components"][0]
    assert state["shift"]["events"] == len(detected)
    raised = [e for e in _events(client) if e["type"] == "raised"]
    assert raised and raised[0]["cycles"] == shift["cycles"]
    assert raised[0]["values"]["engine_event"] == "rate_shift" and raised[0]["values"]["rate_shift"] == shift
    # replay: the same history and the same events
    events = _events(client)
    assert client.post(f"/v1/assets/{aid}/replay").status_code == 200
    assert client.get(f"/v1/assets/{aid}/history").json()["items"] == history
    assert _events(client) == events


def test_a_constant_path_raises_nothing(client, stepped):
    _, constant = stepped
    aid = _asset(client, {})
    client.post("/v1/alert-rules", json={"asset_id": aid, "condition": {"engine_event": "rate_shift"}})
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": _readings(constant, 30)})
    assert r.status_code == 200, r.text
    assert all(h["rate_shift"] is None for h in client.get(f"/v1/assets/{aid}/history").json()["items"])
    assert _events(client) == []


def test_a_change_declared_later_with_a_load_record_is_not_reported_again(client, stepped):
    """The step declared late (a load record at its cycles): the component replays through the load, and
    the shift it had detected is no longer derived: its events are superseded."""
    path, _ = stepped
    aid = _asset(client, {})
    client.post("/v1/alert-rules", json={"asset_id": aid, "condition": {"engine_event": "rate_shift"}})
    first = path.first_after
    client.post(f"/v1/assets/{aid}/measurements", json={"measurements": _readings(path, first + 8)})
    assert any(e["type"] == "raised" for e in _events(client))
    r = client.post(f"/v1/assets/{aid}/loads", json={"loads": [
        {"component": "c1", "cycles": float(path.change_at), "load": {"delta_sigma_mpa": DELTA_SIGMA * RATIO}}]})
    assert r.status_code == 200 and r.json()["replayed"] == ["c1"], r.text
    assert all(h["rate_shift"] is None for h in client.get(f"/v1/assets/{aid}/history").json()["items"])
    assert all(e["superseded_at"] is not None for e in _events(client) if e["type"] == "raised")


def test_shift_settings_are_validated_at_their_field(client):
    r = client.post("/v1/assets", json={"name": "p", "components": [
        {"id": "c1", "model": model_dict(), "estimator": {"shift": {"jump_sd": -1}}}]})
    assert_problem(r, 422, ["body", "components", 0, "estimator", "shift", "jump_sd"])
    r = client.post("/v1/assets", json={"name": "p", "components": [
        {"id": "c1", "model": model_dict(), "estimator": {"shift": {"mode": "magic"}}}]})
    assert_problem(r, 422, ["body", "components", 0, "estimator", "shift", "mode"])
