"""``/v1/fleets`` and ``from_fleet`` priors over HTTP on small synthetic fleets (SPEC §6).

Each fleet is drawn from a known population (tests/factories.py: (log10 C, m)
jointly normal with ρ = −0.9, infinite-plate cracks read with Gaussian noise)
and posted through the API as assets and measurements, then fitted over HTTP.
"""

from __future__ import annotations

import json
import math
from datetime import timedelta
from typing import Any

import pytest

from app.config import get_settings
from app.db.models import FleetFitRecord, utcnow
from app.db.session import get_sessionmaker
from app.estimation.fleet.settings import FleetSettings
from tests.factories import (
    FLEET_MEAN,
    FLEET_NOISE_M,
    FLEET_SD,
    fleet_paths,
    plate_cycles_to,
    plate_measurements,
    steam_turbine,
)
from tests.helpers import (
    DISTURBED_FLEET,
    assert_problem,
    build_fleet,
    from_fleet_component,
    member_model,
    poll,
)

FAST = {"tune_noise": False}
ACME, ZETA = {"X-API-Key": "k-acme"}, {"X-API-Key": "k-zeta"}


#: the noise levels a member without a disturbance copies (``noise.without_disturbance``)
LEVELS = ("measurement_noise_m", "process_noise")


def fit(client, name: str, body: dict | None = FAST, status: int = 201, headers=None, **params):
    r = client.post(f"/v1/fleets/{name}/prior", json=body, headers=headers, params=params)
    assert r.status_code == status, r.text
    return r



@pytest.fixture
def sync_limit(monkeypatch):
    """Set FLEET_FIT_SYNC_MAX_MEASUREMENTS for the running app (settings are read per request)."""
    def set_limit(n: int) -> None:
        monkeypatch.setenv("FLEET_FIT_SYNC_MAX_MEASUREMENTS", str(n))
        get_settings.cache_clear()

    yield set_limit
    get_settings.cache_clear()



# ------------------------------------------------------------------------------ fitting
def test_fit_recovers_the_population_and_records_its_provenance(client):
    posted = build_fleet(client, "hp-rotors", n=5, seed=3)
    r = fit(client, "hp-rotors")
    body = r.json()
    assert r.headers["location"] == f"/v1/fleets/hp-rotors/prior/fits/{body['id']}"
    assert body["status"] == "succeeded" and body["fleet"] == "hp-rotors" and body["error"] is None
    assert body["finished_at"] >= body["created_at"]
    assert body["settings"] == FleetSettings(**FAST).model_dump()

    # Tolerance: three standard errors of the mean of 5 draws from the population
    # (sd 0.08 in log10 C, 0.04 in m); the per-member fits add little on 20 readings each.
    tol = [3 * sd / math.sqrt(5) for sd in FLEET_SD]
    for got, want, t in zip(body["mean"], FLEET_MEAN, tol, strict=True):
        assert abs(got - want) <= t, (body["mean"], FLEET_MEAN)
    cov = body["cov"]
    assert cov[0][0] > 0 and cov[0][0] * cov[1][1] > cov[0][1] ** 2
    # the predictive covariance is the population's plus the mean's uncertainty (positive definite)
    extra = [[cov[i][j] - body["population_cov"][i][j] for j in range(2)] for i in range(2)]
    assert extra[0][0] > 0 and extra[0][0] * extra[1][1] > extra[0][1] ** 2
    assert body["correlation"] < 0, "the population's negative correlation is found"
    assert 0.5 * FLEET_NOISE_M < body["noise"]["measurement_noise_m"] < 2 * FLEET_NOISE_M

    members = posted["members"]
    n_posted = sum(len(rs) for _, rs in members.values())
    assert body["n_components"] == len(members) == 5 and body["n_measurements"] == n_posted
    assert {p["key"]: p["n_measurements"] for p in body["per_component"]} == {
        k: len(rs) for k, (_, rs) in members.items()}
    assert [m["key"] for m in body["members"]] == list(members), "members in creation order"
    assert all(m["key"] == f"{m['asset_id']}/{m['component_id']}" for m in body["members"])
    assert body["excluded"] == []
    # the check's threshold is the service's, so the dashboard and the CLI flag the same stages
    from app.estimation.fleet.validation import COVERAGE_WARN
    assert body["coverage_warn_below"] == COVERAGE_WARN == 0.8

    assert client.get(r.headers["location"]).json() == body
    assert client.get("/v1/fleets/hp-rotors/prior").json() == body


def test_default_settings_fit_a_tiny_fleet(client):
    build_fleet(client, "tiny", n=4, seed=5, readings=12)
    r = client.post("/v1/fleets/tiny/prior")  # no body: FleetSettings() defaults, noise tuning on
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["status"] == "succeeded" and body["settings"] == FleetSettings().model_dump()
    assert body["n_components"] == 4 and body["n_measurements"] == 48


def _seq_of(client, aid: str, component: str, cycles: float) -> int:
    items = client.get(f"/v1/assets/{aid}/measurements", params={"limit": 1000}).json()["items"]
    [seq] = [m["seq"] for m in items if m["component"] == component and m["cycles"] == cycles]
    return seq


def test_a_retracted_measurement_no_longer_counts_in_a_fit(client):
    """A retracted reading leaves the fit as if it had never been posted, and a new reading may
    take its cycles (the fit then uses the new one)."""
    posted = build_fleet(client, "retr", n=3, per_asset=3)
    aid = posted["assets"][0]
    readings = posted["members"][f"{aid}/c0"][1]
    before = fit(client, "retr").json()

    # a wrong reading forced past the guard, then retracted
    late = readings[-1][0] + 100.0
    r = client.post(f"/v1/assets/{aid}/measurements",
                    json={"measurements": [{"component": "c0", "cycles": late, "value": 0.045, "force": True}]})
    assert r.status_code == 200, r.text
    assert client.delete(f"/v1/assets/{aid}/measurements/{_seq_of(client, aid, 'c0', late)}").status_code == 200
    after = fit(client, "retr").json()
    assert (after["mean"], after["cov"], after["n_measurements"]) == (before["mean"], before["cov"],
                                                                     before["n_measurements"])
    assert after["per_component"] == before["per_component"]

    # the last true reading retracted and posted again at the same cycles
    cycles, value = readings[-1]
    assert client.delete(f"/v1/assets/{aid}/measurements/{_seq_of(client, aid, 'c0', cycles)}").status_code == 200
    r = client.post(f"/v1/assets/{aid}/measurements",
                    json={"measurements": [{"component": "c0", "cycles": cycles, "value": value, "force": True}]})
    assert r.status_code == 200, r.text
    again = fit(client, "retr").json()
    assert (again["mean"], again["cov"], again["n_measurements"]) == (before["mean"], before["cov"],
                                                                     before["n_measurements"])


def test_latest_fit_is_the_newest_succeeded_one(client):
    build_fleet(client, "f", n=3, per_asset=3)
    first = fit(client, "f").json()
    second = fit(client, "f", body={"tune_noise": False, "seed": 9}).json()
    assert first["id"] != second["id"]
    assert client.get("/v1/fleets/f/prior").json()["id"] == second["id"]
    assert client.get(f"/v1/fleets/f/prior/fits/{first['id']}").json() == first


def test_list_fleets_with_member_counts(client):
    posted = build_fleet(client, "alpha", n=3, per_asset=2)
    build_fleet(client, "beta", n=1, per_asset=1, readings=4)
    # a component of an alpha asset that overrides the asset's label
    body = {"name": "mixed", "fleet": "alpha", "seed": 1, "components": [
        {"id": "a", "model": member_model(), "estimator": {"method": "pf", "n_particles": 100}},
        {"id": "g", "fleet": "gamma", "model": member_model(), "estimator": {"method": "pf", "n_particles": 100}}]}
    mixed = client.post("/v1/assets", json=body).json()
    assert [c["fleet"] for c in mixed["components"]] == ["alpha", "gamma"] and mixed["fleet"] == "alpha"
    fitted = fit(client, "alpha").json()

    listed = client.get("/v1/fleets").json()
    assert listed["total"] == 3 and [f["name"] for f in listed["items"]] == ["alpha", "beta", "gamma"]
    alpha, beta, gamma = listed["items"]
    n_alpha = sum(len(rs) for _, rs in posted["members"].values())
    assert alpha == {"name": "alpha", "n_assets": len(posted["assets"]) + 1, "n_components": 4,
                     "n_measurements": n_alpha,
                     "latest_fit": {"id": fitted["id"], "finished_at": fitted["finished_at"]}}
    assert beta == {"name": "beta", "n_assets": 1, "n_components": 1, "n_measurements": 4, "latest_fit": None}
    assert gamma["n_components"] == 1 and gamma["n_measurements"] == 0
    page = client.get("/v1/fleets", params={"limit": 1, "offset": 1}).json()
    assert page["total"] == 3 and [f["name"] for f in page["items"]] == ["beta"]
    assert_problem(client.get("/v1/fleets", params={"limit": 0}), 422, ["query", "limit"])


# ------------------------------------------------------------------------------ refusals
def test_a_fleet_of_two_is_422_and_stores_nothing(client):
    build_fleet(client, "pair", n=2, per_asset=1)
    problem = assert_problem(fit(client, "pair", status=422), 422, ["path", "name"])
    assert problem["detail"].endswith("the fleet has 2 usable component(s), at least 3 are needed"), \
        "both members are usable: the detail names no exclusions"
    assert_problem(client.get("/v1/fleets/pair/prior"), 404)
    assert client.get("/v1/fleets").json()["items"][0]["latest_fit"] is None


def test_members_without_enough_readings_are_named(client):
    build_fleet(client, "thin", n=3, per_asset=3, readings=5)
    problem = assert_problem(fit(client, "thin", status=422), 422)
    assert "5 measurements" in problem["detail"] and "at least 8" in problem["detail"]
    # a lower threshold makes the same fleet usable
    assert fit(client, "thin", body={"tune_noise": False, "min_measurements": 5}).json()["n_components"] == 3


def test_unknown_fleet_and_unknown_fit_are_404(client):
    assert_problem(fit(client, "nobody", status=404), 404)
    assert_problem(client.get("/v1/fleets/nobody/prior"), 404)
    build_fleet(client, "f", n=3, per_asset=3)
    assert_problem(client.get("/v1/fleets/f/prior"), 404)  # members but no fit yet
    fitted = fit(client, "f").json()
    assert_problem(client.get("/v1/fleets/f/prior/fits/not-a-fit"), 404)
    assert_problem(client.get(f"/v1/fleets/other/prior/fits/{fitted['id']}"), 404)


@pytest.mark.parametrize("body,loc", [
    ({"tune_noise": False, "surprise": 1}, ["body", "surprise"]),
    ({"min_measurements": 2}, ["body", "min_measurements"]),
    ({"n_particles": "many"}, ["body", "n_particles"]),
])
def test_invalid_settings_are_422(client, body, loc):
    build_fleet(client, "f", n=3, per_asset=3)
    assert_problem(fit(client, "f", body=body, status=422), 422, loc)
    assert_problem(client.get("/v1/fleets/f/prior"), 404)


def test_invalid_fleet_names_are_422(client):
    assert_problem(client.post("/v1/fleets/bad name!/prior", json=FAST), 422, ["path", "name"])
    assert_problem(client.get(f"/v1/fleets/{'x' * 65}/prior"), 422, ["path", "name"])
    # dots alone are path segments a client normalises away: such a fleet's URLs could not be used
    assert_problem(client.get("/v1/fleets/.../prior"), 422, ["path", "name"])
    for mutate, loc in [(lambda b: b.update(fleet="no spaces"), ["body", "fleet"]),
                        (lambda b: b["components"][0].update(fleet=""), ["body", "components", 0, "fleet"]),
                        (lambda b: b.update(fleet=".."), ["body", "fleet"]),
                        (lambda b: b["components"][0].update(fleet="."), ["body", "components", 0, "fleet"]),
                        (lambda b: b["components"][0]["model"]["prior"].update(from_fleet=".."),
                         ["body", "components", 0, "model", "prior", "from_fleet"])]:
        body = {"name": "a", "components": [{"id": "c", "model": member_model()}]}
        mutate(body)
        assert_problem(client.post("/v1/assets", json=body), 422, loc)
    assert client.get("/v1/assets").json()["total"] == 0


def test_tenants_cannot_see_each_others_fleets(keyed_client):
    c = keyed_client
    build_fleet(c, "shared-name", n=3, per_asset=3, headers=ACME)
    fitted = fit(c, "shared-name", headers=ACME).json()
    assert_problem(c.get("/v1/fleets/shared-name/prior", headers=ZETA), 404)
    assert_problem(c.get(f"/v1/fleets/shared-name/prior/fits/{fitted['id']}", headers=ZETA), 404)
    assert_problem(fit(c, "shared-name", headers=ZETA, status=404), 404)
    assert c.get("/v1/fleets", headers=ZETA).json() == {"items": [], "total": 0}
    body = {"name": "intruder", "components": [from_fleet_component("c", "shared-name")]}
    assert_problem(c.post("/v1/assets", json=body, headers=ZETA), 422,
                    ["body", "components", 0, "model", "prior", "from_fleet"])
    assert c.post("/v1/assets", json=body, headers=ACME).status_code == 201
    assert_problem(c.get("/v1/fleets", headers={}), 401)
    assert_problem(fit(c, "shared-name", headers={"X-API-Key": "wrong"}, status=401), 401)


def test_two_tenants_with_fleets_of_one_name_each_fit_their_own(keyed_client):
    """Same-name fleets of two tenants never pool: each fit reads its tenant's members and readings,
    and each tenant's list shows its own latest fit."""
    c = keyed_client
    acme = build_fleet(c, "rotors", n=3, per_asset=3, seed=3, headers=ACME)
    zeta = build_fleet(c, "rotors", n=4, per_asset=2, seed=8, headers=ZETA)
    mine = fit(c, "rotors", headers=ACME).json()
    theirs = fit(c, "rotors", headers=ZETA).json()
    for answer, posted in ((mine, acme), (theirs, zeta)):
        assert [m["key"] for m in answer["members"]] == list(posted["members"])
        assert answer["n_measurements"] == sum(len(rs) for _, rs in posted["members"].values())
    assert mine["mean"] != theirs["mean"]
    for headers, answer, posted in ((ACME, mine, acme), (ZETA, theirs, zeta)):
        [listed] = c.get("/v1/fleets", headers=headers).json()["items"]
        assert listed["latest_fit"]["id"] == answer["id"], listed
        assert listed["n_components"] == len(posted["members"])
        assert c.get("/v1/fleets/rotors/prior", headers=headers).json()["id"] == answer["id"]


# ------------------------------------------------------------------------------ background
def test_large_fits_run_in_the_background(client, sync_limit):
    posted = build_fleet(client, "big", n=3, per_asset=3)
    sync_limit(10)
    r = fit(client, "big", status=202)
    running = r.json()
    assert running["status"] == "running" and running["mean"] is None and running["finished_at"] is None
    assert r.headers["location"] == f"/v1/fleets/big/prior/fits/{running['id']}"
    assert running["n_measurements"] == sum(len(rs) for _, rs in posted["members"].values())
    done = poll(client, r.headers["location"])
    assert done["status"] == "succeeded", done
    assert done["n_components"] == 3 and len(done["per_component"]) == 3 and done["mean"] is not None
    assert done["created_at"] == running["created_at"] and done["finished_at"] is not None
    assert client.get("/v1/fleets/big/prior").json() == done


@pytest.fixture
def sync_work(monkeypatch):
    """Set FLEET_FIT_SYNC_MAX_WORK (readings × scored members) for the running app."""
    def set_limit(n: int) -> None:
        monkeypatch.setenv("FLEET_FIT_SYNC_MAX_WORK", str(n))
        get_settings.cache_clear()

    yield set_limit
    get_settings.cache_clear()


def test_a_fit_whose_readings_times_scored_members_exceed_the_work_limit_runs_in_the_background(client, sync_work):
    """3 members of 20 readings, all scored by the check: 60 × 3 = 180; the check's members count, so
    the same fit without the check runs in the request."""
    build_fleet(client, "scored", n=3, per_asset=3)
    sync_work(179)
    r = fit(client, "scored", body={**FAST, "cross_check": True}, status=202)
    assert poll(client, r.headers["location"])["status"] == "succeeded"
    fit(client, "scored", body={**FAST, "cross_check": False}, status=201)
    sync_work(180)
    fit(client, "scored", body={**FAST, "cross_check": True}, status=201)


@pytest.mark.parametrize("settings, field", [
    ({"n_particles": "500"}, "n_particles"), ({"cross_check": 1}, "cross_check"),
    ({"tune_noise": "false"}, "tune_noise"), ({"seed": 1.0}, "seed"),
])
def test_fit_settings_are_strictly_typed(client, settings, field):
    build_fleet(client, "typed", n=3, per_asset=3)
    assert_problem(client.post("/v1/fleets/typed/prior", json=settings), 422, ["body", field])
    assert_problem(client.get("/v1/fleets/typed/prior"), 404)


def test_wait_false_forces_the_background(client):
    build_fleet(client, "f", n=3, per_asset=3)
    r = fit(client, "f", status=202, wait="false")
    done = poll(client, r.headers["location"])
    assert done["status"] == "succeeded"
    assert done["mean"] == fit(client, "f").json()["mean"], "the same data and settings give the same fit"


def test_a_background_fit_that_fails_reports_why(client, sync_limit):
    build_fleet(client, "flat", n=2, per_asset=2)
    body = {"name": "stuck", "seed": 1, "fleet": "flat",
            "components": [{"id": "c0", "model": member_model(), "estimator": {"method": "pf", "n_particles": 100}}]}
    aid = client.post("/v1/assets", json=body).json()["id"]
    flat = [{"component": "c0", "cycles": 100.0 * (i + 1), "value": 0.0101} for i in range(10)]
    assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": flat}).status_code == 200
    sync_limit(0)
    r = fit(client, "flat", status=202)  # three members have enough readings: accepted
    done = poll(client, r.headers["location"])
    assert done["status"] == "failed" and done["mean"] is None
    assert f"{aid}/c0" in done["error"] and "usable" in done["error"]
    assert_problem(client.get("/v1/fleets/flat/prior"), 404)


def test_a_background_fit_that_cannot_have_enough_members_is_refused_up_front(client, sync_limit):
    build_fleet(client, "pair", n=2, per_asset=1)
    sync_limit(0)
    problem = assert_problem(fit(client, "pair", status=422), 422, ["path", "name"])
    assert problem["detail"].endswith("at least 8 measurements, at least 3 are needed"), problem["detail"]
    with get_sessionmaker()() as session:
        assert session.query(FleetFitRecord).count() == 0, "a refused fit stores nothing"


def _broken_engine(*_args, **_kwargs):
    raise RuntimeError("engine exploded")


def test_an_engine_failure_is_a_500_that_stores_nothing(client, monkeypatch):
    from fastapi.testclient import TestClient

    from app.main import create_app
    from app.services import fleets as service

    build_fleet(client, "f", n=3, per_asset=3)
    monkeypatch.setattr(service, "fit_fleet", _broken_engine)
    with TestClient(create_app(), raise_server_exceptions=False) as plain:
        problem = assert_problem(plain.post("/v1/fleets/f/prior", json=FAST), 500)
    assert "engine exploded" not in problem["detail"], "internals are logged, not answered"
    with get_sessionmaker()() as session:
        assert session.query(FleetFitRecord).count() == 0


def test_an_engine_failure_in_the_background_marks_the_fit_failed(client, monkeypatch):
    from app.services import fleets as service

    build_fleet(client, "f", n=3, per_asset=3)
    monkeypatch.setattr(service, "fit_fleet", _broken_engine)
    r = fit(client, "f", status=202, wait="false")
    done = poll(client, r.headers["location"])
    assert done["status"] == "failed" and done["finished_at"]
    assert "logged" in done["error"] and "engine exploded" not in done["error"], "internals stay in the log"
    assert_problem(client.get("/v1/fleets/f/prior"), 404)


def test_a_stale_running_fit_is_reported_as_failed(client):
    settings = FleetSettings().model_dump()
    rows = {
        "stale": FleetFitRecord(id="fit-stale", tenant="default", fleet="f", status="running",
                                created_at=utcnow() - timedelta(minutes=11), settings=settings, members=[],
                                n_components=0, n_measurements=0),
        "fresh": FleetFitRecord(id="fit-fresh", tenant="default", fleet="f", status="running",
                                created_at=utcnow() - timedelta(minutes=1), settings=settings, members=[],
                                n_components=0, n_measurements=0),
    }
    with get_sessionmaker()() as session:
        session.add_all(rows.values())
        session.commit()
    stale = client.get("/v1/fleets/f/prior/fits/fit-stale").json()
    assert stale["status"] == "failed" and "10 minutes" in stale["error"]
    assert client.get("/v1/fleets/f/prior/fits/fit-fresh").json()["status"] == "running"
    assert_problem(client.get("/v1/fleets/f/prior"), 404)


# ------------------------------------------------------------------------------ from_fleet
def test_from_fleet_copies_the_fit_and_explicit_values_win(client):
    build_fleet(client, "hp", **DISTURBED_FLEET)
    fitted = fit(client, "hp", body=None).json()  # default settings: the noise levels are tuned
    noise = fitted["noise"]
    assert noise["disturbance"]["supported"], "this test needs a fit that finds a disturbance"
    explicit_paris = {"mean": [-9.9, 3.7], "cov": [[0.01, -0.004], [-0.004, 0.0025]]}
    explicit = from_fleet_component("explicit", "hp", measurement_noise_m=0.0005, process_noise=0.07)
    explicit["model"]["prior"]["paris"] = explicit_paris
    explicit["estimator"] = {"method": "pf_upi", "n_particles": 100, "disturbance_scale": 0.3,
                             "liu_west": "marginal", "disturbance_memory_cycles": None}
    independent = from_fleet_component("independent", "hp")
    independent["model"]["prior"].update(log10_c={"mean": -9.8, "sd": 0.1}, m={"mean": 3.8, "sd": 0.05})
    copied_component = from_fleet_component("copied", "hp")
    copied_component["estimator"]["method"] = "coupling_aware"  # the default: a method with a disturbance
    body = {"name": "new-rotor", "seed": 4,
            "components": [copied_component, explicit, independent]}
    r = client.post("/v1/assets", json=body)
    assert r.status_code == 201, r.text
    created = r.json()
    assert client.get(f"/v1/assets/{created['id']}").json() == created
    copied, expl, indep = created["components"]
    source = {"fleet": "hp", "fit_id": fitted["id"], "fitted_at": fitted["finished_at"]}
    assert copied["prior_source"] == expl["prior_source"] == indep["prior_source"] == source
    assert copied["fleet"] == expl["fleet"] == "hp", "a from_fleet component joins the fleet"

    model = copied["model"]
    assert model["prior"]["paris"] == {"mean": fitted["mean"], "cov": fitted["cov"]}
    assert "log10_c" not in model["prior"] and model["prior"]["crack_m"] == {"mean": 0.01, "sd": 0.0}
    for key in ("measurement_noise_m", "process_noise", "reference_cycles"):
        assert model[key] == noise[key], key
    assert model["geometry"] == member_model()["geometry"], "the request's own fields are kept"
    assert copied["estimator"]["disturbance_scale"] == noise["disturbance_scale"]
    assert copied["estimator"].get("disturbance_memory_cycles") == noise["disturbance_memory_cycles"]
    assert copied["estimator"]["liu_west"] == "joint" and copied["estimator"]["n_particles"] == 100
    assert copied["disturbance_scale"] == noise["disturbance_scale"]

    assert expl["model"]["prior"]["paris"] == explicit_paris
    assert expl["model"]["measurement_noise_m"] == 0.0005 and expl["model"]["process_noise"] == 0.07
    assert expl["model"]["reference_cycles"] == noise["reference_cycles"]
    assert expl["estimator"]["disturbance_scale"] == 0.3 and expl["estimator"]["liu_west"] == "marginal"
    assert expl["disturbance_scale"] == 0.3 and expl["method"] == "pf_upi"
    assert expl["estimator"]["disturbance_memory_cycles"] == noise["disturbance_memory_cycles"], \
        "a null counts as not given: the fleet's memory"

    assert indep["model"]["prior"]["paris"] is None
    assert indep["model"]["prior"]["log10_c"] == {"mean": -9.8, "sd": 0.1}
    # a method without a disturbance (here pf) copies the noise levels fitted without one
    plain = noise["without_disturbance"]
    assert indep["model"]["measurement_noise_m"] == plain["measurement_noise_m"]
    pf_member = from_fleet_component("pf", "hp")  # and, the disturbance being kept, the prior fitted for it
    r = client.post("/v1/assets", json={"name": "pf-rotor", "components": [pf_member]})
    assert r.status_code == 201, r.text
    assert r.json()["components"][0]["model"]["prior"]["paris"] == {"mean": plain["mean"], "cov": plain["cov"]}
    assert plain["cov"] != fitted["cov"]
    assert indep["model"]["process_noise"] == plain["process_noise"] != noise["process_noise"]
    assert indep["estimator"]["disturbance_memory_cycles"] is None


def test_a_fleet_without_a_disturbance_gives_its_members_none(client):
    """Readings without a disturbance (the default synthetic fleet): the fit reports the OU it tried
    and that the AIC rejects it; a ``coupling_aware`` member gets scale 0 and the levels fitted
    without a disturbance, like ``pf``; a member naming its own scale gets the creation memory."""
    build_fleet(client, "plain", n=4, seed=2)
    noise = fit(client, "plain", body=None).json()["noise"]
    tried = noise["disturbance"]
    assert tried["supported"] is False and tried["log_likelihood_gain"] <= tried["parameters"] == 2
    assert tried["fitted_scale"] >= 0 and tried["fitted_memory_cycles"] > 0
    assert noise["disturbance_scale"] == 0.0 and noise["disturbance_memory_cycles"] is None
    plain = noise["without_disturbance"]
    assert {k: noise[k] for k in LEVELS} == {k: plain[k] for k in LEVELS}
    assert plain["mean"] is plain["cov"] is None, "without a disturbance every member gets the one prior"
    member = from_fleet_component("ca", "plain")
    member["estimator"]["method"] = "coupling_aware"
    own = from_fleet_component("own", "plain")
    own["estimator"] = {"method": "coupling_aware", "n_particles": 100, "disturbance_scale": 0.2}
    null = from_fleet_component("null", "plain")  # a null memory counts as not given (docs/fleets.md)
    null["estimator"] = {"method": "pf_upi", "n_particles": 100, "disturbance_memory_cycles": None}
    r = client.post("/v1/assets", json={"name": "p", "components": [member, own, null]})
    assert r.status_code == 201, r.text
    ca, mine, nulled = r.json()["components"]
    assert ca["estimator"]["disturbance_scale"] == ca["disturbance_scale"] == 0.0
    assert {k: ca["model"][k] for k in LEVELS} == {k: plain[k] for k in LEVELS}
    assert mine["disturbance_scale"] == 0.2
    creation = 10 * noise["reference_cycles"]
    assert mine["estimator"]["disturbance_memory_cycles"] == ca["estimator"]["disturbance_memory_cycles"] == creation
    assert nulled["estimator"]["disturbance_memory_cycles"] == creation


def test_a_member_of_a_fleet_without_a_disturbance_may_keep_its_em(client):
    """``estimator.em.prior_scale`` on a ``coupling_aware`` member of a fleet whose fit drops the
    disturbance: the member gets scale 0 from the fleet, keeps the EM estimate of a coupling bias
    (reported in its state), and the member without the setting tracks as ``pf``."""
    build_fleet(client, "plain", n=4, seed=2)
    assert fit(client, "plain", body=None).json()["noise"]["disturbance_scale"] == 0.0
    comps = []
    for cid, method, em in (("ca", "coupling_aware", None), ("watch", "coupling_aware", {"prior_scale": 0.1}),
                            ("pf", "pf", None)):
        comp = from_fleet_component(cid, "plain")
        comp["estimator"] = {"method": method, "n_particles": 200} | ({"em": em} if em else {})
        comps.append(comp)
    r = client.post("/v1/assets", json={"name": "p", "seed": 3, "components": comps})
    assert r.status_code == 201, r.text
    created = {c["id"]: c for c in r.json()["components"]}
    assert created["watch"]["disturbance_scale"] == 0.0
    assert created["watch"]["estimator"]["em"]["prior_scale"] == 0.1
    aid = r.json()["id"]
    readings = [m for cid in ("ca", "watch", "pf") for m in plate_measurements(8, component=cid)]
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": readings})
    assert r.status_code == 200, r.text
    blocks = {b["id"]: b for b in r.json()["state"]["components"]}
    assert blocks["ca"]["disturbance"] == {"u": 0.0, "se": 0.0}
    assert 0.0 < blocks["watch"]["disturbance"]["se"] < 0.1 and blocks["watch"]["disturbance"]["u"] != 0.0
    bad = from_fleet_component("bad", "plain")
    bad["estimator"] = {"method": "coupling_aware", "em": {"prior_scale": 0}}
    assert_problem(client.post("/v1/assets", json={"name": "q", "components": [bad]}), 422,
                   ["body", "components", 0, "estimator", "em", "prior_scale"])


def test_a_coupled_member_scales_the_fleet_disturbance_by_the_allocation(client):
    build_fleet(client, "hp", **DISTURBED_FLEET)
    noise = fit(client, "hp", body=None).json()["noise"]
    assert noise["disturbance_scale"] > 0, "this test needs a fit that finds a disturbance"
    system = client.post("/v1/systems", json=steam_turbine()).json()
    losses = {u["id"]: u["coupling_loss"] for u in system["coupling"]["units"]}
    comps = [dict(from_fleet_component(cid, "hp"), unit_id=unit,
                  estimator={"method": "coupling_aware"}) for cid, unit in (("rotor", "f4"), ("tank", "f11"))]
    body = {"name": "t", "system_id": system["id"], "particle_budget": 600, "components": comps}
    r = client.post("/v1/assets", json=body)
    assert r.status_code == 201, r.text
    top = max(losses["f4"], losses["f11"])
    for comp, unit in zip(r.json()["components"], ("f4", "f11"), strict=True):
        assert comp["estimator"]["disturbance_scale"] == noise["disturbance_scale"], "stored as copied"
        assert comp["disturbance_scale"] == pytest.approx(noise["disturbance_scale"] * losses[unit] / top)


def test_a_component_label_wins_over_joining_the_prior_fleet(client):
    build_fleet(client, "hp", n=3, per_asset=3)
    fit(client, "hp")
    comp = dict(from_fleet_component("c", "hp"), fleet="lp")
    created = client.post("/v1/assets", json={"name": "a", "fleet": "ip", "components": [
        comp, from_fleet_component("d", "hp")]}).json()
    assert [c["fleet"] for c in created["components"]] == ["lp", "ip"]
    assert [c["prior_source"]["fleet"] for c in created["components"]] == ["hp", "hp"]


def test_a_refit_changes_neither_an_existing_member_nor_its_replay(client):
    build_fleet(client, "hp", n=4, seed=6)
    first = fit(client, "hp").json()
    body = {"name": "newcomer", "seed": 8, "components": [from_fleet_component("c0", "hp")]}
    created = client.post("/v1/assets", json=body).json()
    aid = created["id"]
    (theta, readings), = [p for p in fleet_paths(1, seed=99)]
    ms = [{"component": "c0", "cycles": x, "value": v} for x, v in readings]
    assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[:10]}).status_code == 200
    replayed = client.post(f"/v1/assets/{aid}/replay")
    assert replayed.status_code == 200, replayed.text
    before = replayed.json()
    assert before == client.get(f"/v1/assets/{aid}/state").json()

    # the newcomer is now a member: its readings change the next fit
    second = fit(client, "hp").json()
    assert second["n_components"] == 5 and second["mean"] != first["mean"]
    assert client.get(f"/v1/assets/{aid}").json() == created, "the copied prior is not re-read"
    assert client.post(f"/v1/assets/{aid}/replay").json() == before, "replay is bit-identical"
    assert client.get(f"/v1/assets/{aid}/state").json() == before
    later = client.post("/v1/assets", json={"name": "later", "components": [from_fleet_component("c", "hp")]})
    assert later.json()["components"][0]["prior_source"]["fit_id"] == second["id"]
    assert later.json()["components"][0]["model"]["prior"]["paris"]["mean"] == second["mean"]


@pytest.mark.parametrize("setup", ["none", "no_fit", "failed_only"])
def test_from_fleet_without_a_succeeded_fit_is_422(client, setup):
    if setup != "none":
        build_fleet(client, "f", n=2 if setup == "failed_only" else 3, per_asset=3)
    if setup == "failed_only":
        with get_sessionmaker()() as session:
            session.add(FleetFitRecord(id="failed", tenant="default", fleet="f", status="failed",
                                       created_at=utcnow(), finished_at=utcnow(), error="boom",
                                       settings=FleetSettings().model_dump(), members=[],
                                       n_components=2, n_measurements=40))
            session.commit()
    before = client.get("/v1/assets").json()["total"]
    body = {"name": "a", "components": [{"id": "ok", "model": member_model()}, from_fleet_component("c", "f")]}
    problem = assert_problem(client.post("/v1/assets", json=body), 422,
                              ["body", "components", 1, "model", "prior", "from_fleet"])
    assert "'f'" in problem["detail"] and "no succeeded prior fit" in problem["detail"]
    assert client.get("/v1/assets").json()["total"] == before, "nothing is stored"


@pytest.mark.parametrize("mutate,loc", [
    (lambda c: c["model"]["prior"].update(m={"mean": 3.0}), ["model", "prior"]),
    (lambda c: c["model"]["prior"].update(m={"mean": 3.0}, log10_c={"mean": -10.0},
                                          paris={"mean": [-10, 3], "cov": [[1, 0], [0, 1]]}), ["model", "prior"]),
    (lambda c: c["model"]["prior"].update(from_fleet="bad name"), ["model", "prior", "from_fleet"]),
    (lambda c: c["model"]["prior"].pop("crack_m"), ["model", "prior", "crack_m"]),
    (lambda c: c["model"].update(measurement_noise_m=-1), ["model", "measurement_noise_m"]),
    (lambda c: c["estimator"].update(disturbance_scale=-1), ["estimator", "disturbance_scale"]),
])
def test_invalid_from_fleet_models_are_422(client, mutate, loc):
    build_fleet(client, "hp", n=3, per_asset=3)
    fit(client, "hp")
    comp = from_fleet_component("c", "hp")
    mutate(comp)
    assert_problem(client.post("/v1/assets", json={"name": "a", "components": [comp]}), 422,
                    ["body", "components", 0, *loc])


def test_without_from_fleet_the_noise_level_is_still_required(client):
    model = member_model()
    del model["measurement_noise_m"]
    r = client.post("/v1/assets", json={"name": "a", "components": [{"id": "c", "model": model}]})
    problem = assert_problem(r, 422, ["body", "components", 0, "model", "measurement_noise_m"])
    assert problem["errors"] == [{"loc": ["body", "components", 0, "model", "measurement_noise_m"],
                                  "msg": "Field required"}]


# ------------------------------------------------------------------------------ joint priors
def correlated_model(cov: list[list[float]]) -> dict[str, Any]:
    model = member_model()
    model["prior"] = {"crack_m": {"mean": 0.01, "sd": 0.0},
                      "paris": {"mean": list(FLEET_MEAN), "cov": cov}}
    return model


def test_a_correlated_prior_is_accepted_without_a_fleet(client):
    cov = [[0.0064, -0.00288], [-0.00288, 0.0016]]
    body = {"name": "a", "seed": 2, "components": [{"id": "c", "model": correlated_model(cov),
                                                    "estimator": {"method": "pf", "n_particles": 200}}]}
    r = client.post("/v1/assets", json=body)
    assert r.status_code == 201, r.text
    comp = r.json()["components"][0]
    assert comp["model"]["prior"]["paris"] == {"mean": list(FLEET_MEAN), "cov": cov}
    assert comp["prior_source"] is None and comp["fleet"] is None
    state = client.get(f"/v1/assets/{r.json()['id']}/state").json()["components"][0]
    assert abs(state["m"]["mean"] - FLEET_MEAN[1]) < 0.05 and abs(state["log10_c"]["mean"] - FLEET_MEAN[0]) < 0.1


@pytest.mark.parametrize("cov,loc,words", [
    ([[0.0064, -0.002], [-0.003, 0.0016]], ["paris"], "symmetric"),
    ([[0.0064, 0.01], [0.01, 0.0016]], ["paris"], "positive definite"),
    ([[-0.0064, 0.0], [0.0, 0.0016]], ["paris"], "positive definite"),
    ([[float("nan"), 0.0], [0.0, 0.0016]], ["paris", "cov", 0, 0], "finite"),
    ([[0.0064, 0.0], [0.0, float("inf")]], ["paris", "cov", 1, 1], "finite"),
    ([[0.0064, 0.0]], ["paris", "cov"], None),
])
def test_an_invalid_joint_covariance_is_422_naming_the_field(client, cov, loc, words):
    body = {"name": "a", "components": [{"id": "c", "model": correlated_model(cov)}]}
    raw = json.dumps(body)  # NaN and Infinity as the bare tokens a careless client sends
    r = client.post("/v1/assets", content=raw, headers={"content-type": "application/json"})
    problem = assert_problem(r, 422, ["body", "components", 0, "model", "prior", *loc])
    if words:
        assert any(words in e["msg"] for e in problem["errors"]), problem["errors"]
    assert client.get("/v1/assets").json()["total"] == 0


# ------------------------------------------------------------------------------ early life
def test_a_fleet_prior_gives_a_better_early_life_rul_than_independent_constants(client):
    """The point of a fleet (issue 15 "Done when"): eight members fitted over HTTP; four new members
    of the same population each tracked twice on one asset, from the fleet (from_fleet, the default
    method) and from the independent published constants of tests/factories.plate_model (log10 C sd
    0.48, m sd 0.2), both with their first three readings (15 % of life).  The fleet's median RUL must
    be at least twice as close to the truth on average and its 90 % interval at least three times
    narrower, and still cover the truth for most members."""
    build_fleet(client, "early", n=8, seed=1)
    fit(client, "early", body=None)
    errors = {"fleet": [], "independent": []}
    widths = {"fleet": [], "independent": []}
    covered = 0
    for i, ((log10_c, m), readings) in enumerate(fleet_paths(4, seed=99)):
        fleet_member = from_fleet_component("fleet", "early")
        fleet_member["estimator"] = {"n_particles": 2000}
        independent = {"id": "independent", "model": member_model(), "estimator": {"n_particles": 2000}}
        r = client.post("/v1/assets", json={"name": f"new-{i}", "seed": i, "components": [fleet_member, independent]})
        assert r.status_code == 201, r.text
        aid = r.json()["id"]
        early = [{"component": c, "cycles": x, "value": v} for c in ("fleet", "independent") for x, v in readings[:3]]
        assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": early}).status_code == 200
        rul = {c["id"]: c for c in client.get(f"/v1/assets/{aid}/rul").json()["components"]}
        life = plate_cycles_to(0.05, m, 10.0 ** log10_c)  # plate_model's critical crack
        truth = life - readings[2][0]
        for name in errors:
            q = rul[name]["rul_cycles"]["quantiles"]
            errors[name].append(abs(q["0.5"] - truth) / truth)
            widths[name].append((q["0.95"] - q["0.05"]) / truth)
        q = rul["fleet"]["rul_cycles"]["quantiles"]
        covered += q["0.05"] <= truth <= q["0.95"]
    mean = {k: sum(v) / len(v) for k, v in errors.items()}
    width = {k: sum(v) / len(v) for k, v in widths.items()}
    assert mean["fleet"] < 0.5 * mean["independent"], mean
    assert width["fleet"] < width["independent"] / 3, width
    assert covered >= 3, (covered, errors, widths)
