"""``GET /v1/assets/summary``: every asset's ranking figures, by RUL 5 % quantile, paged, the tenant's own."""

from __future__ import annotations

import numpy as np
import pytest

from app.services import asset_figures, asset_summary
from app.services.asset_figures import AssetFigures, ComponentFigures
from app.services.asset_summary import Row, nice_horizon
from tests.factories import asset_body, plate_measurements
from tests.helpers import assert_problem

KEY, OTHER = {"X-API-Key": "k-acme"}, {"X-API-Key": "k-zeta"}


def _asset(client, name: str, readings: int, *, components=("c1",), headers=None, noise=None,
           labels=None) -> str:
    extra = {} if labels is None else {"labels": labels}
    r = client.post("/v1/assets", json=asset_body(name, components=list(components), **extra), headers=headers or {})
    assert r.status_code == 201, r.text
    aid = r.json()["id"]
    batch = [m for cid in components for m in plate_measurements(readings, component=cid, noise=noise)]
    if batch:
        r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": batch}, headers=headers or {})
        assert r.status_code == 200, r.text
    return aid


def _summary(client, query: str = "", headers=None) -> dict:
    r = client.get(f"/v1/assets/summary{query}", headers=headers or {})
    assert r.status_code == 200, r.text
    return r.json()


@pytest.fixture
def plant(client) -> dict[str, str]:
    """Plates read 3, 6 and 9 times (the more readings, the longer the crack, the shorter the RUL), one
    never inspected and one of two components, the second read further than the first."""
    made = {f"read {n}": _asset(client, f"read {n}", n) for n in (3, 6, 9)}
    made["never"] = _asset(client, "never", 0)
    r = client.post("/v1/assets", json=asset_body("pair", components=["c1", "c2"]))
    pair = made["pair"] = r.json()["id"]
    batch = plate_measurements(4, component="c1") + plate_measurements(8, component="c2")
    assert client.post(f"/v1/assets/{pair}/measurements", json={"measurements": batch}).status_code == 200
    return made


def test_the_summary_ranks_by_the_rul_5_percent_quantile_with_the_never_inspected_last(client, plant):
    got = _summary(client, "?horizon_cycles=2000")
    assert got["total"] == 5 and got["horizon_cycles"] == 2000 and got["horizon_default"] is False
    items = got["items"]
    assert [i["asset_id"] for i in items][-1] == plant["never"] and items[-1]["inspected"] is False
    q05 = [i["rul_q05_cycles"] for i in items[:-1]]
    assert all(q is not None for q in q05) and q05 == sorted(q05)
    assert {i["name"] for i in items[:-1]} == {"read 3", "read 6", "read 9", "pair"}
    for item in items:  # each figure is the RUL read's, at the same horizon
        rul = client.get(f"/v1/assets/{item['asset_id']}/rul?quantiles=0.05,0.5&horizon_cycles=2000").json()
        free = client.get(f"/v1/assets/{item['asset_id']}/rul?quantiles=0.05,0.5,0.95").json()["system"]
        assert item["failure_probability"] == pytest.approx(rul["system"]["failure_probability"]["p"], abs=1e-12)
        assert item["rul_q05_cycles"] == free["rul_cycles"]["quantiles"]["0.05"]
        assert item["rul_median_cycles"] == free["rul_cycles"]["median"]
        assert item["rul_q95_cycles"] == free["rul_cycles"]["quantiles"]["0.95"]
        state = {c["id"]: c for c in client.get(f"/v1/assets/{item['asset_id']}/state").json()["components"]}
        by_q05 = {c["id"]: c["rul_cycles"]["quantiles"]["0.05"] for c in rul["components"]}
        assert item["driving_component"] == min(by_q05, key=lambda k: by_q05[k])
        crack = state[item["driving_component"]]["crack_m"]["mean"]
        assert item["crack_ratio"] == pytest.approx(crack / 0.05, rel=1e-9)
        assert item["version"] == (1 if item["inspected"] else 0)  # one batch of readings each
        for c in item["components"]:
            assert c["critical_crack_m"] == 0.05 and c["crack_m"] == pytest.approx(state[c["id"]]["crack_m"]["mean"])
            assert c["rul_q05_cycles"] == pytest.approx(by_q05[c["id"]])
    pair = next(i for i in items if i["name"] == "pair")
    assert [c["id"] for c in pair["components"]] == ["c1", "c2"] and all(c["inspected"] for c in pair["components"])
    assert pair["rul_q05_cycles"] < min(c["rul_q05_cycles"] for c in pair["components"]), "the first of two to fail"


def test_without_a_horizon_the_summary_takes_the_median_rul_and_says_how_many_rows_saturate(client, plant):
    got = _summary(client)
    medians = sorted(i["rul_median_cycles"] for i in got["items"] if i["inspected"])
    assert got["horizon_default"] is True and got["median_rul_cycles"] == pytest.approx(float(np.median(medians)))
    assert got["horizon_cycles"] == nice_horizon(got["median_rul_cycles"])
    assert got["saturated_fraction"] < 0.8
    assert _summary(client, "?horizon_cycles=1")["saturated_fraction"] == 1.0, "nothing fails within a cycle"
    assert _summary(client, "?horizon_cycles=1e12")["saturated_fraction"] == 1.0


def test_the_summary_is_paged_and_follows_a_new_reading(client, plant):
    whole = [i["asset_id"] for i in _summary(client, "?horizon_cycles=3000")["items"]]
    pages = [_summary(client, f"?horizon_cycles=3000&limit=2&offset={k}") for k in (0, 2, 4, 6)]
    assert [i["asset_id"] for p in pages for i in p["items"]] == whole
    assert [len(p["items"]) for p in pages] == [2, 2, 1, 0] and {p["total"] for p in pages} == {5}
    # the never-inspected plate is read: it is ranked with the others now, by its new figures
    before = _summary(client, "?horizon_cycles=3000")["items"][-1]
    batch = plate_measurements(12, component="c1")
    assert client.post(f"/v1/assets/{plant['never']}/measurements", json={"measurements": batch}).status_code == 200
    after = _summary(client, "?horizon_cycles=3000")["items"]
    now = next(i for i in after if i["asset_id"] == plant["never"])
    assert before["asset_id"] == plant["never"] and not before["inspected"] and before["version"] == 0
    assert now["inspected"] and now["version"] == 1 and now["rul_q05_cycles"] != before["rul_q05_cycles"]
    q05 = [i["rul_q05_cycles"] for i in after]
    assert q05 == sorted(q05)


def test_each_tenant_sees_its_own_assets_only(keyed_client):
    mine = _asset(keyed_client, "acme rotor", 4, headers=KEY)
    theirs = _asset(keyed_client, "zeta rotor", 5, headers=OTHER)
    assert [i["asset_id"] for i in _summary(keyed_client, headers=KEY)["items"]] == [mine]
    other = _summary(keyed_client, headers=OTHER)
    assert [i["asset_id"] for i in other["items"]] == [theirs] and other["total"] == 1
    assert_problem(keyed_client.get("/v1/assets/summary"), 401)


@pytest.mark.parametrize(("query", "field"), [
    ("horizon_cycles=0", "horizon_cycles"), ("horizon_cycles=-5", "horizon_cycles"),
    ("horizon_cycles=lots", "horizon_cycles"), ("horizon_cycles=2e12", "horizon_cycles"),
    ("limit=0", "limit"), ("limit=1001", "limit"), ("offset=-1", "offset"), ("limit=ten", "limit"),
])
def test_a_bad_query_is_a_422_naming_its_field(client, query, field):
    assert_problem(client.get(f"/v1/assets/summary?{query}"), 422, ["query", field])


def test_an_empty_tenant_has_an_empty_summary(client):
    got = _summary(client)
    assert got == {"items": [], "total": 0, "excluded": 0, "horizon_cycles": asset_summary.FALLBACK_HORIZON,
                   "horizon_default": True, "median_rul_cycles": None, "saturated_fraction": 0.0}


def _figures(q05: float | None, inspected: bool = True) -> AssetFigures:
    comp = ComponentFigures("c1", q05, q05, 0.01, 0.05, inspected, 0.0)
    return AssetFigures(1, (comp,), q05, q05, q05, np.zeros(0), np.zeros(0))


def test_rows_without_a_finite_rul_come_after_those_with_one_and_the_never_inspected_last():
    rows = [Row("a", "never", None, None, _figures(10.0, inspected=False), {}),
            Row("b", "no rul", None, None, _figures(None), {}),
            Row("c", "late", None, None, _figures(900.0), {}),
            Row("d", "soon", None, None, _figures(20.0), {})]
    assert [r.name for r in sorted(rows, key=lambda r: r.sort_key)] == ["soon", "late", "no rul", "never"]


def test_a_horizon_is_rounded_to_two_significant_digits():
    assert [nice_horizon(x) for x in (23_456.0, 987.0, 1_049_999.0, 0.2)] == [23_000.0, 990.0, 1_000_000.0, 1.0]


# --- labels: the run-to-failure test records (docs/ui.md) ---------------------------------------------


def test_an_asset_keeps_its_labels_sorted_and_the_summary_names_them(client):
    r = client.post("/v1/assets", json=asset_body("bench coupon", labels=["test-record", "batch:7"]))
    assert r.status_code == 201, r.text
    aid = r.json()["id"]
    assert r.json()["labels"] == ["batch:7", "test-record"]
    assert client.get(f"/v1/assets/{aid}").json()["labels"] == ["batch:7", "test-record"]
    plain = client.post("/v1/assets", json=asset_body("rotor")).json()
    assert plain["labels"] == []
    listed = {a["id"]: a["labels"] for a in client.get("/v1/assets").json()["items"]}
    assert listed == {aid: ["batch:7", "test-record"], plain["id"]: []}
    items = {i["asset_id"]: i["labels"] for i in _summary(client)["items"]}
    assert items == listed


def test_the_label_filters_keep_the_assets_in_service_and_rank_and_take_the_horizon_from_them(client):
    """The ranking, the default horizon and the counts are of the rows the filters keep."""
    records = [_asset(client, f"record {n}", n, labels=["test-record"]) for n in (14, 16)]
    service = [_asset(client, f"rotor {n}", n) for n in (3, 5, 7)]
    everything = _summary(client)
    assert everything["total"] == 5 and everything["excluded"] == 0
    kept = _summary(client, "?exclude_label=test-record")
    assert [i["asset_id"] for i in kept["items"]] == [i["asset_id"] for i in everything["items"]
                                                        if i["asset_id"] not in records]
    assert set(service) == {i["asset_id"] for i in kept["items"]}
    assert kept["total"] == 3 and kept["excluded"] == 2 and kept["horizon_default"] is True
    medians = [i["rul_median_cycles"] for i in kept["items"]]
    assert kept["median_rul_cycles"] == pytest.approx(float(np.median(medians)))
    assert kept["median_rul_cycles"] != everything["median_rul_cycles"], "the horizon is of the rows kept"
    only = _summary(client, "?label=test-record&limit=1")
    assert only["total"] == 2 and only["excluded"] == 3
    assert [i["asset_id"] for i in only["items"]] == [next(i["asset_id"] for i in everything["items"]
                                                          if i["asset_id"] in records)]
    assert _summary(client, "?label=test-record&label=other")["total"] == 0, "every label asked for"
    assert _summary(client, "?exclude_label=other&exclude_label=test-record")["total"] == 3


def test_the_label_filters_count_the_tenants_own_assets_only(keyed_client):
    mine = _asset(keyed_client, "acme rotor", 4, headers=KEY)
    _asset(keyed_client, "acme record", 9, headers=KEY, labels=["test-record"])
    _asset(keyed_client, "zeta record", 9, headers=OTHER, labels=["test-record"])
    theirs = _asset(keyed_client, "zeta rotor", 5, headers=OTHER)
    got = _summary(keyed_client, "?exclude_label=test-record", headers=KEY)
    assert [i["asset_id"] for i in got["items"]] == [mine] and got["excluded"] == 1
    only = _summary(keyed_client, "?label=test-record", headers=OTHER)
    assert [i["name"] for i in only["items"]] == ["zeta record"] and only["excluded"] == 1
    assert theirs not in {i["asset_id"] for i in only["items"]}


@pytest.mark.parametrize(("query", "loc"), [
    ("label=", ["query", "label"]), ("label=two%20words", ["query", "label"]),
    ("exclude_label=-lead", ["query", "exclude_label"]), ("label=" + "x" * 65, ["query", "label"]),
    ("label=test-record&exclude_label=test-record", ["query", "exclude_label"]),
    ("&".join(f"label=l{k}" for k in range(33)), ["query", "label"]),
])
def test_a_bad_label_filter_is_a_422_naming_its_field(client, query, loc):
    body = assert_problem(client.get(f"/v1/assets/summary?{query}"), 422, loc)
    assert len(body["errors"]) >= 1


@pytest.mark.parametrize("labels", [
    ["test-record", "test-record"], [""], ["two words"], ["x" * 65], [f"l{k}" for k in range(33)], "test-record",
    [7],
])
def test_bad_labels_at_creation_are_a_422_naming_the_field(client, labels):
    assert_problem(client.post("/v1/assets", json=asset_body("coupon", labels=labels)), 422, ["body", "labels"])
    assert client.get("/v1/assets").json()["total"] == 0


# --- the figures kept across restarts (asset_figures) --------------------------------------------------


def _forget_in_memory() -> None:
    """What a restart forgets: the figures and the sessions each worker keeps."""
    from app.services.session_store import session_cache

    asset_figures.FIGURES.clear()
    session_cache().clear()


def test_a_restarted_worker_reads_the_stored_figures_rather_than_computing_them(client, plant, monkeypatch):
    first = _summary(client, "?horizon_cycles=3000")
    asset_figures.STORER.wait()
    _forget_in_memory()
    computed = []
    monkeypatch.setattr(asset_figures, "figures_of", lambda *a: computed.append(a) or pytest.fail("computed"))
    again = _summary(client, "?horizon_cycles=3000")
    assert again == first and computed == [] and len(asset_figures.FIGURES) == 5, "every figure read back"


def test_stored_figures_of_another_version_or_engine_are_computed_again(client, plant, monkeypatch):
    before = {i["asset_id"]: i for i in _summary(client, "?horizon_cycles=3000")["items"]}
    asset_figures.STORER.wait()
    batch = plate_measurements(12, component="c1")
    assert client.post(f"/v1/assets/{plant['never']}/measurements", json={"measurements": batch}).status_code == 200
    _forget_in_memory()
    real, computed = asset_figures.figures_of, []
    monkeypatch.setattr(asset_figures, "figures_of", lambda *a: computed.append(a) or real(*a))
    now = {i["asset_id"]: i for i in _summary(client, "?horizon_cycles=3000")["items"]}
    assert len(computed) == 1 and now[plant["never"]]["version"] == 1 and now[plant["never"]]["inspected"]
    assert {k: v for k, v in now.items() if k != plant["never"]} == {k: v for k, v in before.items()
                                                                     if k != plant["never"]}
    asset_figures.STORER.wait()
    _forget_in_memory()
    monkeypatch.setattr(asset_figures, "FIGURES_FORMAT", asset_figures.FIGURES_FORMAT + 1)  # a new engine
    computed.clear()
    assert {i["asset_id"]: i for i in _summary(client, "?horizon_cycles=3000")["items"]} == now
    assert len(computed) == 5, "rows of another format are not used"


def test_the_stored_figures_are_the_tenants_own_and_go_with_the_asset(keyed_client):
    from sqlalchemy import func, select

    from app.db.models import StoredFigures
    from app.db.session import get_sessionmaker

    mine = _asset(keyed_client, "acme rotor", 4, headers=KEY)
    theirs = _asset(keyed_client, "zeta rotor", 5, headers=OTHER)
    _summary(keyed_client, headers=KEY)
    _summary(keyed_client, headers=OTHER)
    asset_figures.STORER.wait()
    with get_sessionmaker()() as session:
        assert set(asset_figures.stored_figures(session, "acme", [mine, theirs])) == {mine}, "never another's"
        assert set(asset_figures.stored_figures(session, "zeta", [mine, theirs])) == {theirs}
    assert keyed_client.delete(f"/v1/assets/{mine}", headers=KEY).status_code == 204
    with get_sessionmaker()() as session:
        assert session.scalar(select(func.count()).select_from(StoredFigures)) == 1, "deleted with its asset"


def test_a_stored_payload_reads_back_exactly_and_a_bad_one_is_refused():
    comp = ComponentFigures("c1", 120.5, 300.0, 0.0123, 0.05, True, 900.0)
    figures = AssetFigures(3, (comp, ComponentFigures("c2", None, None, 0.01, 0.04, False, 0.0)), 100.0, 250.0,
                           None, np.array([1.0, 2.5, 7.0]), np.array([0.2, 0.5, 0.9]))
    back = asset_figures.decode(asset_figures.encode(figures))
    assert back.components == figures.components and (back.version, back.rul_q05, back.rul_q95) == (3, 100.0, None)
    assert back.times.tolist() == [1.0, 2.5, 7.0] and back.within.tolist() == [0.2, 0.5, 0.9]
    assert back.failure_probability(3.0) == figures.failure_probability(3.0) == 0.5
    for bad in (b"", b"\x05\x00\x00\x00{}", asset_figures.encode(figures)[:-8]):
        with pytest.raises(ValueError):
            asset_figures.decode(bad)


def test_a_database_that_refuses_the_write_leaves_the_figures_unstored(client, plant, caplog):
    from sqlalchemy import create_engine

    broken = create_engine("sqlite:////nonexistent-dir/x.db")
    figures = asset_figures.FIGURES
    _summary(client)
    asset_figures.STORER.wait()
    some = [(plant["read 3"], next(f for aid, (_, f) in figures._items.items() if aid == plant["read 3"]))]
    asset_figures.store_figures(broken, some)  # logged, not raised
    assert "were not stored" in caplog.text


# --- PATCH /v1/assets/{id}: marking an asset stored before as a test record ----------------------------


def test_an_asset_stored_before_is_marked_a_test_record_and_leaves_the_ranking(client, plant):
    aid = plant["read 9"]
    before = _summary(client, "?exclude_label=test-record")
    r = client.patch(f"/v1/assets/{aid}", json={"labels": ["test-record", "coupon"]})
    assert r.status_code == 200, r.text
    assert r.json()["labels"] == ["coupon", "test-record"] and r.json()["id"] == aid
    assert client.get(f"/v1/assets/{aid}").json()["labels"] == ["coupon", "test-record"]
    after = _summary(client, "?exclude_label=test-record")
    assert aid not in {i["asset_id"] for i in after["items"]} and after["excluded"] == before["excluded"] + 1
    assert [i["asset_id"] for i in after["items"]] == [i["asset_id"] for i in before["items"] if i["asset_id"] != aid]
    item = next(i for i in _summary(client)["items"] if i["asset_id"] == aid)
    assert item["version"] == 1 and item["labels"] == ["coupon", "test-record"], "its figures and version unchanged"
    assert client.patch(f"/v1/assets/{aid}", json={"labels": []}).json()["labels"] == []
    assert _summary(client, "?exclude_label=test-record")["total"] == before["total"]


@pytest.mark.parametrize("body", [
    {"labels": ["a", "a"]}, {"labels": ["bad label"]}, {"labels": None}, {}, {"labels": "test-record"},
    {"labels": [], "name": "renamed"},
])
def test_a_bad_change_is_a_422_and_changes_nothing(client, plant, body):
    aid = plant["read 3"]
    problem = assert_problem(client.patch(f"/v1/assets/{aid}", json=body), 422)
    assert all(e["loc"][0] == "body" for e in problem["errors"]), problem["errors"]
    got = client.get(f"/v1/assets/{aid}").json()
    assert got["labels"] == [] and got["name"] == "read 3"


def test_another_tenants_asset_cannot_be_labelled(keyed_client):
    theirs = _asset(keyed_client, "zeta rotor", 3, headers=OTHER)
    assert_problem(keyed_client.patch(f"/v1/assets/{theirs}", json={"labels": ["test-record"]}, headers=KEY), 404)
    assert_problem(keyed_client.patch("/v1/assets/no-such", json={"labels": []}, headers=KEY), 404)
    assert keyed_client.get(f"/v1/assets/{theirs}", headers=OTHER).json()["labels"] == []
    assert_problem(keyed_client.patch(f"/v1/assets/{theirs}", json={"labels": []}), 401)
