"""Bad readings over HTTP: refusals change nothing, outliers follow the component's policy,
and a retraction or correction rebuilds the session exactly (docs/estimation.md, docs/sessions.md)."""

from __future__ import annotations

import json

import pytest

from tests.helpers import assert_problem

#: The README's rotor: CT specimen, W = 0.05 m (readings of 0.0475 m or more are impossible).
ROTOR_MODEL = {
    "geometry": {"type": "ct", "width_m": 0.05, "thickness_m": 0.01}, "load": {"delta_p_n": 4000.0},
    "critical_crack_m": 0.035, "measurement_noise_m": 0.0002,
    "prior": {"crack_m": {"mean": 0.0125, "sd": 0.0003}, "log10_c": {"mean": -11.0, "sd": 0.3},
              "m": {"mean": 3.0, "sd": 0.2}},
}
READINGS = [{"component": "rotor", "cycles": 1000.0 * (i + 1), "value": v}
            for i, v in enumerate([0.01252, 0.01258, 0.01262, 0.01270, 0.01276])]


def _asset(client, name="rotor", outliers=None, method="pf", n=500, seed=21):
    estimator = {"method": method, "n_particles": n}
    if outliers is not None:
        estimator["outliers"] = outliers
    r = client.post("/v1/assets", json={"name": name, "seed": seed, "components": [
        {"id": "rotor", "model": ROTOR_MODEL, "estimator": estimator}]})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _post(client, aid, ms, status=200, headers=None):
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms}, headers=headers)
    assert r.status_code == status, r.text
    return r.json()


def _everything(client, aid, headers=None):
    """What a reader sees of the asset: state, RUL, history and measurements (ids and times aside)."""
    state = client.get(f"/v1/assets/{aid}/state", headers=headers).json()["components"]
    rul = client.get(f"/v1/assets/{aid}/rul", headers=headers).json()["components"]
    history = client.get(f"/v1/assets/{aid}/history", headers=headers).json()["items"]
    return state, rul, [{k: v for k, v in h.items() if k != "seq"} for h in history]


def _predicted(client, aid, cycles):
    """The predictive distribution (mean, sd) of a reading at ``cycles``, as a refusal reports it."""
    body = _post(client, aid, [{"component": "rotor", "cycles": cycles, "value": 0.04}], status=422)
    predicted = body["reading"]["predicted"]
    return predicted["mean_m"], predicted["sd_m"]


def test_a_reading_in_millimetres_is_refused_and_changes_nothing(client):
    aid = _asset(client)
    _post(client, aid, READINGS[:2])
    before = _everything(client, aid)
    body = _post(client, aid, [READINGS[2], {"component": "rotor", "cycles": 12000, "value": 13.1}], status=422)
    assert {"type", "title", "status", "detail"} <= body.keys() and body["status"] == 422
    assert body["detail"] == "13.1 m exceeds the specimen's 0.0475 m limit; values are in metres"
    assert body["errors"][0]["loc"] == ["body", "measurements", 1, "value"]
    assert body["reading"]["item"] == 1 and body["reading"]["verdict"] == "impossible"
    assert body["reading"]["limit_m"] == pytest.approx(0.0475)
    assert _everything(client, aid) == before
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == 2
    # force does not make the impossible possible
    body = _post(client, aid, [{"component": "rotor", "cycles": 12000, "value": 13.1, "force": True}], status=422)
    assert "exceeds" in body["detail"]


def test_max_plausible_m_is_refused_too(client):
    model = {**ROTOR_MODEL, "max_plausible_m": 0.03}
    r = client.post("/v1/assets", json={"name": "capped", "components": [
        {"id": "rotor", "model": model, "estimator": {"method": "pf", "n_particles": 200}}]})
    aid = r.json()["id"]
    body = _post(client, aid, [{"component": "rotor", "cycles": 1000, "value": 0.031}], status=422)
    assert "max_plausible_m of 0.03 m" in body["detail"]


def test_an_outlier_under_each_policy(client):
    reject, robust, accept = (_asset(client, name=p, outliers=p) for p in ("reject", "robust", "accept"))
    for aid in (reject, robust, accept):
        _post(client, aid, READINGS)
    mean, sd = _predicted(client, reject, 6000)
    outlier = {"component": "rotor", "cycles": 6000, "value": round(mean + 9 * sd, 7)}

    before = _everything(client, reject)
    body = _post(client, reject, [outlier], status=422)
    predicted = body["reading"]["predicted"]
    assert body["reading"]["verdict"] == "outlier" and body["reading"]["sigmas"] == pytest.approx(9, rel=1e-3)
    assert predicted["low_m"] == pytest.approx(mean - 8 * sd) and predicted["high_m"] == pytest.approx(mean + 8 * sd)
    assert "force" in body["detail"] and body["errors"][0]["loc"] == ["body", "measurements", 0, "value"]
    assert _everything(client, reject) == before

    forced = _post(client, reject, [{**outlier, "force": True}])
    assert forced["applied"] == 1
    state = _post(client, robust, [outlier])["state"]["components"][0]
    assert state["degenerate"] is False and state["ess"] > 100
    _post(client, accept, [outlier])

    def treatments(aid):
        items = client.get(f"/v1/assets/{aid}/measurements").json()["items"]
        history = client.get(f"/v1/assets/{aid}/history").json()["items"]
        return [m["treatment"] for m in items][-1], [h["treatment"] for h in history][-1]

    assert treatments(reject) == ("forced", "forced")
    assert treatments(robust) == ("robust", "robust")
    assert treatments(accept) == ("normal", "normal")
    # a replay repeats each reading as it was applied
    for aid in (reject, robust):
        before = _everything(client, aid)
        assert client.post(f"/v1/assets/{aid}/replay").status_code == 200
        assert _everything(client, aid) == before


def test_ndjson_and_websocket_answer_a_problem_for_the_bad_line_and_go_on(client):
    nd, ws = _asset(client, name="nd"), _asset(client, name="ws")
    bad = {"component": "rotor", "cycles": 3500, "value": 13.1}
    lines = [READINGS[0], READINGS[1], bad, READINGS[3]]
    r = client.post(f"/v1/assets/{nd}/measurements", content="".join(json.dumps(m) + "\n" for m in lines),
                    headers={"content-type": "application/x-ndjson"})
    answers = [json.loads(line) for line in r.text.splitlines()]
    assert [a.get("status") for a in answers] == [None, None, 422, None]
    assert answers[2]["errors"][0]["loc"] == ["body", "line", 3, "value"]
    assert answers[2]["reading"]["verdict"] == "impossible"
    with client.websocket_connect(f"/v1/assets/{ws}/stream") as sock:
        replies = []
        for m in lines:
            sock.send_text(json.dumps(m))
            replies.append(sock.receive_json())
    assert [a.get("status") for a in replies] == [None, None, 422, None]
    assert replies[2]["errors"][0]["loc"] == ["message", 3, "value"]
    assert client.get(f"/v1/assets/{nd}/measurements").json()["total"] == 3


def test_retracting_an_accepted_bad_reading_gives_the_asset_that_never_saw_it(client):
    clean, dirty = _asset(client, name="clean", outliers="accept"), _asset(client, name="dirty", outliers="accept")
    _post(client, clean, READINGS)
    slip = {"component": "rotor", "cycles": 2500, "value": 0.0300}  # accepted, and the cloud degenerates
    _post(client, dirty, READINGS[:2] + [slip] + READINGS[2:])
    history = client.get(f"/v1/assets/{dirty}/history").json()["items"]
    assert history[2]["degenerate"] is True
    slip_seq = client.get(f"/v1/assets/{dirty}/measurements").json()["items"][2]["seq"]

    r = client.delete(f"/v1/assets/{dirty}/measurements/{slip_seq}")
    assert r.status_code == 200, r.text
    answer = r.json()
    assert answer["measurement"]["retracted_at"] is not None
    assert answer["change"]["action"] == "retract" and answer["change"]["after"] is None
    assert answer["change"]["before"] == {"value": 0.03, "sigma_m": None, "treatment": "normal"}
    assert answer["change"]["key_name"] == "open"
    assert _everything(client, dirty) == _everything(client, clean)
    assert answer["state"] == client.get(f"/v1/assets/{dirty}/state").json()["components"][0]

    # listed only on request; measuring its cycles again is allowed; new readings continue both alike
    listed = client.get(f"/v1/assets/{dirty}/measurements").json()
    assert listed["total"] == 5 and slip_seq not in [m["seq"] for m in listed["items"]]
    every = client.get(f"/v1/assets/{dirty}/measurements", params={"include_retracted": "true"}).json()
    assert every["total"] == 6 and [m["seq"] for m in every["items"]] == [1, 2, 3, 4, 5, 6]
    more = [{"component": "rotor", "cycles": 6000.0, "value": 0.01282}]
    _post(client, clean, more)
    _post(client, dirty, more)
    assert _everything(client, dirty) == _everything(client, clean)
    seqs = [m["seq"] for m in client.get(f"/v1/assets/{dirty}/measurements",
                                         params={"include_retracted": "true"}).json()["items"]]
    assert seqs == [1, 2, 3, 4, 5, 6, 7], "a new measurement took a retracted one's number"
    # the same state after a restart of the sessions (a replay from the stored readings)
    assert client.post(f"/v1/assets/{dirty}/replay").status_code == 200
    assert _everything(client, dirty) == _everything(client, clean)
    # twice is a conflict; an unknown number is a 404
    assert_problem(client.delete(f"/v1/assets/{dirty}/measurements/{slip_seq}"), 409)
    assert client.delete(f"/v1/assets/{dirty}/measurements/99").status_code == 404
    changes = client.get(f"/v1/assets/{dirty}/measurement-changes").json()
    assert changes["total"] == 1 and changes["items"][0]["seq"] == slip_seq


def test_a_retracted_reading_can_be_measured_again_at_its_cycles(client):
    aid = _asset(client)
    _post(client, aid, READINGS[:3])
    client.delete(f"/v1/assets/{aid}/measurements/3")
    _post(client, aid, [{**READINGS[2], "value": 0.01263}])
    items = client.get(f"/v1/assets/{aid}/measurements").json()["items"]
    assert [(m["seq"], m["value"]) for m in items] == [(1, 0.01252), (2, 0.01258), (4, 0.01263)]


def test_a_retried_post_of_a_retracted_measurement_is_a_conflict(client):
    aid = _asset(client)
    tagged = [{**m, "id": f"insp-{i}"} for i, m in enumerate(READINGS[:3])]
    _post(client, aid, tagged)
    client.delete(f"/v1/assets/{aid}/measurements/3")
    body = _post(client, aid, [tagged[2]], status=409)
    assert "retracted" in body["detail"]


def test_patch_corrects_a_value_like_an_asset_that_got_it_right(client):
    right, wrong = _asset(client, name="right", outliers="accept"), _asset(client, name="wrong", outliers="accept")
    _post(client, right, READINGS)
    typo = [dict(m) for m in READINGS]
    typo[2]["value"] = 0.02262
    _post(client, wrong, typo)
    r = client.patch(f"/v1/assets/{wrong}/measurements/3", json={"value": READINGS[2]["value"]})
    assert r.status_code == 200, r.text
    change = r.json()["change"]
    assert change["action"] == "correct"
    assert change["before"]["value"] == 0.02262 and change["after"]["value"] == READINGS[2]["value"]
    assert r.json()["measurement"]["value"] == READINGS[2]["value"]
    assert _everything(client, wrong) == _everything(client, right)
    # sigma_m alone
    r = client.patch(f"/v1/assets/{wrong}/measurements/3", json={"sigma_m": 0.0004})
    assert r.status_code == 200 and r.json()["measurement"]["sigma_m"] == 0.0004
    assert client.get(f"/v1/assets/{wrong}/measurement-changes").json()["total"] == 2


def test_a_correction_is_checked_like_a_new_reading(client):
    aid = _asset(client)  # reject
    _post(client, aid, READINGS)
    before = _everything(client, aid)
    body = client.patch(f"/v1/assets/{aid}/measurements/3", json={"value": 0.0300})
    assert body.status_code == 422
    assert body.json()["reading"]["verdict"] == "outlier" and body.json()["errors"][0]["loc"] == ["body", "value"]
    assert _everything(client, aid) == before
    assert client.get(f"/v1/assets/{aid}/measurement-changes").json()["total"] == 0
    body = client.patch(f"/v1/assets/{aid}/measurements/3", json={"value": 13.1, "force": True})
    assert body.status_code == 422 and "exceeds" in body.json()["detail"]
    forced = client.patch(f"/v1/assets/{aid}/measurements/3", json={"value": 0.0300, "force": True})
    assert forced.status_code == 200 and forced.json()["measurement"]["treatment"] == "forced"
    for bad in ({}, {"value": -1}, {"sigma_m": 0}, {"value": 0.013, "cycles": 5}):
        r = client.patch(f"/v1/assets/{aid}/measurements/3", json=bad)
        assert r.status_code == 422, bad
        assert_problem(r, 422)


def test_other_tenants_get_404_and_the_audit_names_the_key(keyed_client):
    acme, zeta = {"X-API-Key": "k-acme"}, {"X-API-Key": "k-zeta"}
    r = keyed_client.post("/v1/assets", headers=acme, json={"name": "r", "components": [
        {"id": "rotor", "model": ROTOR_MODEL, "estimator": {"method": "pf", "n_particles": 200}}]})
    aid = r.json()["id"]
    _post(keyed_client, aid, READINGS[:3], headers=acme)
    assert keyed_client.delete(f"/v1/assets/{aid}/measurements/2", headers=zeta).status_code == 404
    assert keyed_client.patch(f"/v1/assets/{aid}/measurements/2", json={"value": 0.0126},
                              headers=zeta).status_code == 404
    assert keyed_client.get(f"/v1/assets/{aid}/measurement-changes", headers=zeta).status_code == 404
    r = keyed_client.delete(f"/v1/assets/{aid}/measurements/2", headers=acme)
    key_name = r.json()["change"]["key_name"]
    assert key_name.startswith("key-") and len(key_name) == 16 and "k-acme" not in key_name
    assert keyed_client.delete(f"/v1/assets/{aid}/measurements/1").status_code == 401


def test_an_oversized_websocket_message_is_answered_with_a_problem_and_the_socket_stays_open(client):
    aid = _asset(client)
    with client.websocket_connect(f"/v1/assets/{aid}/stream") as sock:
        sock.send_text(json.dumps({**READINGS[0], "id": "x" * 70_000}))
        problem = sock.receive_json()
        assert problem["status"] == 422 and problem["errors"][0]["loc"] == ["message", 1]
        assert "longer than 65536" in problem["detail"]
        sock.send_text(json.dumps(READINGS[0]))
        assert sock.receive_json()["applied"] is True
