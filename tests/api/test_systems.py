"""``/v1/systems`` through the ASGI app on a migrated temporary database."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import networkx as nx
import pytest

from tests.factories import chain_system, steam_turbine, unit
from tests.helpers import assert_problem


def _post(client, body, status=201):
    r = client.post("/v1/systems", json=body)
    assert r.status_code == status, r.text
    return r



def _count_systems(client):
    return client.get("/v1/systems").json()["total"]


def test_create_returns_the_fixed_shape_and_location(client):
    r = _post(client, chain_system(n=3))
    body = r.json()
    assert set(body) == {"id", "name", "units", "couplings", "coupling"}
    assert r.headers["location"] == f"/v1/systems/{body['id']}"
    assert body["units"] == 3 and body["couplings"] == 2
    coupling = body["coupling"]
    assert set(coupling["ahp"]) == {"dimension_weights", "state_severity", "consistency_ratio"}
    assert [u["id"] for u in coupling["units"]] == ["u1", "u2", "u3"]
    assert set(coupling["units"][0]) == {"id", "degree", "entropy", "influence_centrality", "variability",
                                         "coupling_loss", "coupling_index", "betweenness", "pagerank"}


def test_eight_unit_system_matches_spec_numbers(client):
    """An 8-unit system posted over HTTP returns SPEC §2's numbers, recomputed here by hand."""
    # hub h sends "p" to a, b, c; a and b send "q" to d; c sends "r" to d via control; d sends "s" to e, f.
    v = {"timing": [0.5, 0.3, 0.2, 0.0], "precision": [0.4, 0.4, 0.1, 0.1]}
    body = {
        "name": "eight",
        "aspect_weights": {"input": 1.0, "control": 0.5},
        "ahp": {"dimensions": [[1, 3], [1 / 3, 1]]},
        "units": [
            {"id": "h", "name": "hub", "output": ["p"], "variability": v},
            {"id": "a", "name": "a", "input": ["p"], "output": ["q"]},
            {"id": "b", "name": "b", "input": ["p"], "output": ["q"], "variability": v},
            {"id": "c", "name": "c", "input": ["p"], "output": ["r"]},
            {"id": "d", "name": "d", "input": ["q"], "control": ["r"], "output": ["s"], "variability": v},
            {"id": "e", "name": "e", "input": ["s"]},
            {"id": "f", "name": "f", "input": ["s"]},
            {"id": "g", "name": "isolated"},
        ],
    }
    got = {u["id"]: u for u in _post(client, body).json()["coupling"]["units"]}
    edges = {("h", "a"): 1, ("h", "b"): 1, ("h", "c"): 1, ("a", "d"): 1, ("b", "d"): 1,
             ("c", "d"): 0.5, ("d", "e"): 1, ("d", "f"): 1}
    ids = ["h", "a", "b", "c", "d", "e", "f", "g"]
    dc = {i: sum(1 for s, t in edges if i in (s, t)) for i in ids}
    assert dc == {"h": 3, "a": 2, "b": 2, "c": 2, "d": 5, "e": 1, "f": 1, "g": 0}
    ent = {}
    for i in ids:
        outs = [(t, z) for (s, t), z in edges.items() if s == i]
        if len(outs) <= 1:
            ent[i] = 0.0
            continue
        tot = sum(z * dc[t] for t, z in outs)
        ps = [z * dc[t] / tot for t, z in outs]
        ent[i] = -sum(p * math.log(p) for p in ps)
    # dimensions [[1,3],[1/3,1]]: geometric means sqrt(3), sqrt(1/3) → w = (0.75, 0.25)
    w_t, w_p = 0.75, 0.25
    omega = [2 ** k for k in range(4)]
    omega = [x / sum(omega) for x in omega]
    intact = [1, 0, 0, 0]
    max_dc, max_e = max(dc.values()), max(ent.values())
    cl = {}
    for i in ids:
        vi = v if i in ("h", "b", "d") else {"timing": intact, "precision": intact}
        a_i = w_t * sum(p * o for p, o in zip(vi["timing"], omega, strict=True)) + w_p * sum(
            p * o for p, o in zip(vi["precision"], omega, strict=True))
        ec = 0.5 * dc[i] / max_dc + 0.5 * ent[i] / max_e
        cl[i] = ec * a_i
        assert got[i]["degree"] == dc[i]
        assert got[i]["entropy"] == pytest.approx(ent[i], abs=1e-9)
        assert got[i]["variability"] == pytest.approx(a_i, abs=1e-9)
        assert got[i]["influence_centrality"] == pytest.approx(ec, abs=1e-9)
        assert got[i]["coupling_loss"] == pytest.approx(cl[i], abs=1e-9)
    total = sum(cl.values())
    for i in ids:
        assert got[i]["coupling_index"] == pytest.approx(cl[i] / total, abs=1e-9)


def test_list_read_and_pagination(client):
    ids = [_post(client, chain_system(name=f"s{i}")).json()["id"] for i in range(3)]
    page = client.get("/v1/systems", params={"limit": 2, "offset": 1}).json()
    assert page["total"] == 3
    assert [s["id"] for s in page["items"]] == ids[1:3]
    one = client.get(f"/v1/systems/{ids[0]}").json()
    assert one["name"] == "s0" and one["definition"]["units"][0]["id"] == "u1"
    assert one["coupling"] == client.get(f"/v1/systems/{ids[0]}/coupling").json()


@pytest.mark.parametrize("params", [{"limit": 0}, {"limit": 5000}, {"offset": -1}, {"limit": "x"}])
def test_bad_pagination_is_422(client, params):
    assert_problem(client.get("/v1/systems", params=params), 422, ["query"])


def test_delete_then_404(client):
    sid = _post(client, chain_system()).json()["id"]
    assert client.delete(f"/v1/systems/{sid}").status_code == 204
    assert_problem(client.get(f"/v1/systems/{sid}"), 404)
    assert_problem(client.delete(f"/v1/systems/{sid}"), 404)


@pytest.mark.parametrize("path", ["", "/coupling", "/graph", "/allocation?budget=500"])
def test_unknown_system_is_404(client, path):
    assert_problem(client.get(f"/v1/systems/does-not-exist{path}"), 404)


def _invalid_bodies():
    base = chain_system()
    bad_prob = chain_system()
    bad_prob["units"][0]["variability"]["timing"] = [0.5, 0.5, 0.5, 0.0]
    negative = chain_system()
    negative["units"][1]["variability"]["precision"] = [1.2, -0.2, 0.0, 0.0]
    dup = chain_system()
    dup["units"][2]["id"] = "u1"
    unknown_coupling = dict(base, couplings=[{"source": "u1", "target": "zz"}])
    missing_edge = dict(base, couplings=[{"source": "u3", "target": "u1", "remove": True}])
    not_square = dict(base, ahp={"dimensions": [[1, 2, 3], [0.5, 1, 1]]})
    not_reciprocal = dict(base, ahp={"dimensions": [[1, 2], [2, 1]]})
    out_of_range = dict(base, ahp={"dimensions": [[1, 12], [1 / 12, 1]]})
    bad_diagonal = dict(base, ahp={"dimensions": [[2, 1], [1, 1]]})
    inconsistent = dict(base, ahp={"states": [[1, 9, 1 / 9, 1], [1 / 9, 1, 9, 1], [9, 1 / 9, 1, 1], [1, 1, 1, 1]]})
    return [
        ("empty", {"name": "e", "units": []}, ["body", "units"]),
        ("probabilities", bad_prob, ["body", "units", 0, "variability", "timing"]),
        ("negative", negative, ["body", "units", 1, "variability", "precision"]),
        ("duplicate ids", dup, ["body", "units"]),
        ("unknown coupling unit", unknown_coupling, ["body", "couplings"]),
        ("remove missing edge", missing_edge, ["body", "couplings"]),
        ("not square", not_square, ["body", "ahp", "dimensions"]),
        ("not reciprocal", not_reciprocal, ["body", "ahp", "dimensions"]),
        ("out of range", out_of_range, ["body", "ahp", "dimensions"]),
        ("bad diagonal", bad_diagonal, ["body", "ahp", "dimensions"]),
        ("inconsistent", inconsistent, ["body", "ahp"]),
        ("unknown field", dict(base, colour="red"), ["body", "colour"]),
        ("no name", {"units": base["units"]}, ["body", "name"]),
    ]


@pytest.mark.parametrize("case,body,loc", _invalid_bodies(), ids=[c[0] for c in _invalid_bodies()])
def test_invalid_definitions_are_422_and_store_nothing(client, case, body, loc):
    assert_problem(client.post("/v1/systems", json=body), 422, loc)
    assert _count_systems(client) == 0


def test_inconsistent_matrix_accepted_when_allowed_and_cr_reported(client):
    body = chain_system()
    body["allow_inconsistent"] = True
    body["ahp"] = {"states": [[1, 9, 1 / 9, 1], [1 / 9, 1, 9, 1], [9, 1 / 9, 1, 1], [1, 1, 1, 1]]}
    cr = _post(client, body).json()["coupling"]["ahp"]["consistency_ratio"]["states"]
    assert cr > 0.1


def test_malformed_json_is_422(client):
    r = client.post("/v1/systems", content=b"{not json", headers={"content-type": "application/json"})
    assert_problem(r, 422)


def test_json_nested_past_the_decoders_limit_is_a_422_at_the_body_and_stores_nothing(client):
    """100,000 nested arrays overflow the JSON decoder's recursion: a body that cannot be decoded,
    answered like malformed JSON (not a bare 400), for every JSON route."""
    deep = b"[" * 100_000 + b"]" * 100_000
    for path in ("/v1/systems", "/v1/assets"):
        r = client.post(path, content=deep, headers={"content-type": "application/json"})
        body = assert_problem(r, 422, loc=["body"])
        assert "nested too deeply" in body["detail"]
    assert client.get("/v1/systems").json()["total"] == 0
    assert client.get("/v1/assets").json()["total"] == 0


def test_graph_formats(client):
    sid = _post(client, chain_system(n=3)).json()["id"]
    js = client.get(f"/v1/systems/{sid}/graph").json()
    assert [n["id"] for n in js["nodes"]] == ["u1", "u2", "u3"]
    assert {(e["source"], e["target"]) for e in js["edges"]} == {("u1", "u2"), ("u2", "u3")}
    edge = js["edges"][0]
    assert set(edge) == {"source", "target", "weight", "labels", "aspects"}
    assert edge["aspects"] == ["input"] and edge["weight"] == 1.0
    gml = client.get(f"/v1/systems/{sid}/graph", params={"format": "graphml"})
    assert gml.headers["content-type"].startswith("application/graphml+xml")
    parsed = nx.parse_graphml(gml.text)
    assert set(parsed.edges) == {("u1", "u2"), ("u2", "u3")}
    ET.fromstring(gml.text)
    dot = client.get(f"/v1/systems/{sid}/graph", params={"format": "dot"})
    assert dot.headers["content-type"].startswith("text/vnd.graphviz")
    assert '"u1" -> "u2"' in dot.text
    assert_problem(client.get(f"/v1/systems/{sid}/graph", params={"format": "png"}), 422, ["query", "format"])


def test_allocation_sums_to_budget_and_follows_coupling_loss(client):
    created = _post(client, steam_turbine()).json()
    losses = {u["id"]: u["coupling_loss"] for u in created["coupling"]["units"]}
    r = client.get(f"/v1/systems/{created['id']}/allocation", params={"budget": 5000, "units": "f4,f11"})
    assert r.status_code == 200, r.text
    alloc = r.json()["allocation"]
    assert r.json()["budget"] == 5000 and list(alloc) == ["f4", "f11"]
    assert sum(alloc.values()) == 5000
    share = 100 + 4800 * losses["f4"] / (losses["f4"] + losses["f11"])
    assert abs(alloc["f4"] - share) < 1
    everyone = client.get(f"/v1/systems/{created['id']}/allocation", params={"budget": 2000}).json()
    assert sum(everyone["allocation"].values()) == 2000 and len(everyone["allocation"]) == 13


@pytest.mark.parametrize("params,loc", [
    ({"budget": 150, "units": "f4,f11"}, ["query", "budget"]),
    ({"budget": 5000, "units": "f4,nope"}, ["query", "units"]),
    ({"budget": 5000, "units": "f4,f4"}, ["query", "units"]),
    ({"budget": 5000, "units": "f4,"}, ["query", "units"]),
    ({"units": "f4"}, ["query", "budget"]),
    ({"budget": -3}, ["query", "budget"]),
])
def test_allocation_errors(client, params, loc):
    sid = _post(client, steam_turbine()).json()["id"]
    assert_problem(client.get(f"/v1/systems/{sid}/allocation", params=params), 422, loc)


def test_steam_turbine_example_ranks_f4_and_f11_most_variable(client):
    units = _post(client, steam_turbine()).json()["coupling"]["units"]
    top = sorted(units, key=lambda u: u["variability"], reverse=True)[:2]
    assert {u["id"] for u in top} == {"f4", "f11"}


def test_tenants_are_isolated_and_keys_required(keyed_client):
    c = keyed_client
    assert_problem(c.get("/v1/systems"), 401)
    assert_problem(c.get("/v1/systems", headers={"Authorization": "Bearer wrong"}), 401)
    acme = {"Authorization": "Bearer k-acme"}
    zeta = {"X-API-Key": "k-zeta"}
    sid = c.post("/v1/systems", json=chain_system(), headers=acme).json()["id"]
    assert c.get(f"/v1/systems/{sid}", headers=acme).status_code == 200
    assert_problem(c.get(f"/v1/systems/{sid}", headers=zeta), 404)
    assert_problem(c.delete(f"/v1/systems/{sid}", headers=zeta), 404)
    assert c.get("/v1/systems", headers=zeta).json()["total"] == 0
    assert c.get("/healthz").status_code == 200


def test_label_matching_is_normalised_over_http(client):
    body = {"name": "norm", "units": [unit("a", output=["  Lube   OIL "]), unit("b", input=["lube oil"])]}
    assert _post(client, body).json()["couplings"] == 1
