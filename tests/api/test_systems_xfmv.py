"""``POST /v1/systems/import`` and ``GET /v1/systems/{id}/export`` through the ASGI app (SPEC §5, docs/xfmv.md)."""

from __future__ import annotations

import io
import json
import math
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.cli import main as cli_main
from app.config import get_settings
from app.fram.xfmv import MAX_XFMV_BYTES
from tests.helpers import assert_problem
from tests.hostile_xml import BILLION_LAUGHS, EXTERNAL_ENTITY

FIXTURES = Path(__file__).resolve().parents[1] / "fram" / "fixtures"
COOLING = (FIXTURES / "cooling_loop.xfmv").read_bytes()
UNITS = ["f0", "f1", "f2", "f3", "f4"]
LETTERS = {"I": "input", "P": "precondition", "R": "resource", "T": "time", "C": "control"}
XML = {"Content-Type": "application/xml"}


MALFORMED = b'<?xml version="1.0"?>\n<FM>\n  <Functions><Function></Functions>\n</FM>\n'


def _import(client: TestClient, data: bytes = COOLING, status: int = 201, **kwargs):
    r = client.post("/v1/systems/import", content=data, headers=kwargs.pop("headers", XML), **kwargs)
    assert r.status_code == status, r.text
    return r


def _multipart(client: TestClient, options=None, status: int = 201, data: bytes = COOLING, as_file: bool = True):
    files = {"file": ("cooling.xfmv", data, "application/xml")}
    form = None
    if options is not None and as_file:
        files["options"] = ("options.json", json.dumps(options).encode(), "application/json")
    elif options is not None:
        form = {"options": options if isinstance(options, str) else json.dumps(options)}
    r = client.post("/v1/systems/import", files=files, data=form)
    assert r.status_code == status, r.text
    return r



def _total(client: TestClient) -> int:
    return client.get("/v1/systems").json()["total"]


def _graph(client: TestClient, system_id: str) -> dict:
    r = client.get(f"/v1/systems/{system_id}/graph")
    assert r.status_code == 200, r.text
    body = r.json()
    edges = sorted(body["edges"], key=lambda e: (e["source"], e["target"]))
    return {"nodes": sorted(body["nodes"], key=lambda n: n["id"]), "edges": edges}


def _units(body: dict) -> dict[str, dict]:
    return {u["id"]: u for u in body["coupling"]["units"]}


# --- import ---------------------------------------------------------------------------------

@pytest.mark.parametrize("media", ["application/xml", "text/xml; charset=utf-8", "application/octet-stream"])
def test_raw_import_answers_like_post_systems_plus_defaulted(client: TestClient, media: str) -> None:
    r = _import(client, headers={"Content-Type": media})
    body = r.json()
    assert set(body) == {"id", "name", "units", "couplings", "coupling", "defaulted"}
    assert r.headers["location"] == f"/v1/systems/{body['id']}"
    # the drawing has 8 connectors over 6 (source, target) pairs: f1->f2 and f2->f3 carry two each
    assert (body["name"], body["units"], body["couplings"]) == ("Imported FRAM model", 5, 6)
    notes = "\n".join(body["defaulted"])
    assert "units without variability get [1,0,0,0] in both dimensions: f0, f1, f2, f3, f4" in notes
    assert "units without a component (FMV has none): f0, f1, f2, f3, f4" in notes
    assert "the SPEC §2.2 default AHP matrices are used" in notes
    # every unit intact: A_i = omega_0 = 1/15 with the default severity vector (1, 2, 4, 8)/15
    assert all(u["variability"] == pytest.approx(1 / 15) for u in body["coupling"]["units"])
    stored = client.get(f"/v1/systems/{body['id']}").json()
    assert stored["definition"]["units"][2]["metadata"]["fram:function_type"] == "foreground"


OPTIONS = {
    "name": "Cooling loop",
    "variability": {"f2": {"timing": [0.5, 0.3, 0.2, 0.0], "precision": [0.7, 0.3, 0.0, 0.0]}},
    "components": {"f2": {"component": "pump-1", "subsystem": "cooling"}},
    "ahp": {"dimensions": [[1, 3], [1 / 3, 1]]},
}


@pytest.mark.parametrize("as_file", [True, False], ids=["options-file", "options-field"])
def test_multipart_options_change_the_coupling_numbers(client: TestClient, as_file: bool) -> None:
    plain = _units(_import(client).json())
    body = _multipart(client, OPTIONS, as_file=as_file).json()
    assert body["name"] == "Cooling loop"
    notes = "\n".join(body["defaulted"])
    assert "units without variability get [1,0,0,0] in both dimensions: f0, f1, f3, f4" in notes
    assert "units without a component (FMV has none): f0, f1, f3, f4" in notes
    assert "AHP" not in notes and "FMV stores no model name" not in notes
    # AHP by hand: geometric means sqrt(3) and sqrt(1/3) -> w_T = 3/4, w_P = 1/4; omega = (1, 2, 4, 8)/15
    weights = body["coupling"]["ahp"]["dimension_weights"]
    assert (weights["timing"], weights["precision"]) == (pytest.approx(0.75), pytest.approx(0.25))
    a_pump = (0.75 * (0.5 * 1 + 0.3 * 2 + 0.2 * 4) + 0.25 * (0.7 * 1 + 0.3 * 2)) / 15
    got = _units(body)
    assert got["f2"]["variability"] == pytest.approx(a_pump)
    assert got["f2"]["variability"] > plain["f2"]["variability"] == pytest.approx(1 / 15)
    for uid in UNITS:  # the structure is unchanged, so CL_i = EC_i * A_i moves only through A_i
        assert got[uid]["influence_centrality"] == pytest.approx(plain[uid]["influence_centrality"])
        assert got[uid]["coupling_loss"] == pytest.approx(got[uid]["influence_centrality"] * got[uid]["variability"])
    assert got["f2"]["coupling_index"] > plain["f2"]["coupling_index"]
    nodes = {n["id"]: n for n in _graph(client, body["id"])["nodes"]}
    assert (nodes["f2"]["component"], nodes["f2"]["subsystem"]) == ("pump-1", "cooling")


def test_multipart_without_options(client: TestClient) -> None:
    body = _multipart(client).json()
    assert body["units"] == 5 and "FMV stores no model name" in "\n".join(body["defaulted"])


# --- rejected imports -------------------------------------------------------------------------

@pytest.mark.parametrize("data", [BILLION_LAUGHS, EXTERNAL_ENTITY], ids=["billion-laughs", "external-entity"])
def test_entities_are_refused(client: TestClient, data: bytes) -> None:
    body = assert_problem(_import(client, data, status=422), 422, ["body", "xfmv"])
    assert "entities and external references are refused" in body["errors"][0]["msg"]
    assert "root:" not in body["detail"]  # nothing of /etc/passwd comes back
    assert _total(client) == 0


def test_malformed_xml_names_the_line(client: TestClient) -> None:
    body = assert_problem(_import(client, MALFORMED, status=422), 422, ["body", "xfmv"])
    assert "line 3, column 26" in body["errors"][0]["msg"] and "line 3" in body["detail"]
    body = assert_problem(_multipart(client, data=MALFORMED, status=422), 422, ["body", "xfmv"])
    assert "line 3" in body["errors"][0]["msg"]
    assert _total(client) == 0


def test_oversize_declared_body_is_413(client: TestClient) -> None:
    data = b"<FM>" + b" " * MAX_XFMV_BYTES + b"</FM>"
    assert_problem(_import(client, data, status=413), 413)
    assert _total(client) == 0


def test_oversize_streamed_body_is_413(client: TestClient) -> None:
    """A chunked body carries no Content-Length; the size limit still applies while it is read."""
    def chunks() -> Iterator[bytes]:
        yield b"<FM>"
        for _ in range(6):
            yield b" " * (1024 * 1024)
        yield b"</FM>"

    r = client.post("/v1/systems/import", content=chunks(), headers=XML)
    assert "content-length" not in r.request.headers
    body = assert_problem(r, 413)
    assert f"exceeds {MAX_XFMV_BYTES} bytes" in body["detail"]
    assert _total(client) == 0


@pytest.fixture
def roomy_client(database_url: str, monkeypatch: pytest.MonkeyPatch) -> Iterator[TestClient]:
    """A service whose general body limit is above the .xfmv limit, so the route's own check answers."""
    monkeypatch.setenv("MAX_BODY_BYTES", str(4 * MAX_XFMV_BYTES))
    get_settings.cache_clear()
    from app.main import create_app

    with TestClient(create_app()) as test_client:
        yield test_client
    get_settings.cache_clear()


def test_oversize_file_part_is_413(roomy_client: TestClient) -> None:
    data = b"<FM>" + b" " * (MAX_XFMV_BYTES - 8) + b"</FM>"
    assert len(data) == MAX_XFMV_BYTES + 1
    body = assert_problem(_multipart(roomy_client, data=data, status=413), 413)
    assert body["detail"] == f"the .xfmv file exceeds {MAX_XFMV_BYTES} bytes"
    body = assert_problem(_import(roomy_client, data, status=413), 413)
    assert body["detail"] == f"the .xfmv body exceeds {MAX_XFMV_BYTES} bytes"
    assert _total(roomy_client) == 0


@pytest.mark.parametrize("headers", [{"Content-Type": "application/json"}, {"Content-Type": "text/plain"}, {}])
def test_other_content_types_are_415(client: TestClient, headers: dict) -> None:
    r = client.post("/v1/systems/import", content=COOLING, headers=headers)
    assert "not accepted" in assert_problem(r, 415)["detail"]
    assert _total(client) == 0


@pytest.mark.parametrize("options, loc", [
    ("{not json", ["body", "options"]),
    ("[1, 2]", ["body", "options"]),
    ({"variability": {"f9": {"timing": [1, 0, 0, 0]}}}, ["body", "options", "variability", "f9"]),
    ({"variability": {"f2": {"timing": [0.5, 0.6, 0, 0]}}}, ["body", "units", 2, "variability"]),
    ({"ahp": {"dimensions": [[1, 3], [3, 1]]}}, ["body", "ahp"]),
    # network-level error raised while storing: removing an edge that does not exist
    ({"couplings": [{"source": "f4", "target": "f0", "remove": True}]}, ["body", "couplings"]),
])
def test_bad_options_are_422_and_store_nothing(client: TestClient, options, loc) -> None:
    raw = options if isinstance(options, str) else json.dumps(options)
    files = {"file": ("c.xfmv", COOLING, "application/xml"),
             "options": ("options.json", raw.encode(), "application/json")}
    assert_problem(client.post("/v1/systems/import", files=files), 422, loc)
    assert _total(client) == 0


def test_multipart_without_file_part_is_422(client: TestClient) -> None:
    r = client.post("/v1/systems/import", files={"options": ("options.json", b"{}", "application/json")})
    assert_problem(r, 422, ["body", "file"])
    r = client.post("/v1/systems/import", files={"file": ("c.xfmv", COOLING, "application/xml"),
                                                 "extra": ("x", b"1", "text/plain")})
    assert_problem(r, 422, ["body", "extra"])
    assert _total(client) == 0


# --- export and round trip --------------------------------------------------------------------

def test_export_is_an_fmv_file_and_reimports_to_the_same_graph(client: TestClient) -> None:
    first = _multipart(client, {**OPTIONS, "name": 'Cooling "loop"/A'}).json()
    r = client.get(f"/v1/systems/{first['id']}/export", params={"format": "xfmv"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("application/xml")
    # '"' becomes '_', the run '"/' becomes one '_'
    assert r.headers["content-disposition"] == 'attachment; filename="Cooling _loop_A.xfmv"'
    root = ET.fromstring(r.content)
    assert root.tag == "FM" and len(root.findall("Functions/Function")) == 5
    assert len(root.findall("Aspects/Aspect")) == 8
    second = _import(client, r.content).json()
    assert _graph(client, second["id"]) == _graph(client, first["id"])
    assert client.get(f"/v1/systems/{first['id']}/export").content == r.content  # format defaults to xfmv


def test_native_system_round_trips_through_export(client: TestClient) -> None:
    """A system posted as JSON, with ids that are not f<n> and with overrides, survives export + import."""
    definition = {
        "name": "Kühlkreis",
        "units": [
            {"id": "boiler", "name": "Raise steam", "output": ["Steam"], "component": "boiler-1"},
            {"id": "turbine", "name": "Expand steam", "input": ["steam"], "output": ["Torque"]},
            {"id": "gen", "name": "Generate", "input": ["Torque"], "control": ["Steam"]},
        ],
        "couplings": [{"source": "gen", "target": "boiler"}, {"source": "boiler", "target": "gen", "remove": True}],
    }
    created = client.post("/v1/systems", json=definition)
    assert created.status_code == 201, created.text
    r = client.get(f"/v1/systems/{created.json()['id']}/export")
    assert r.headers["content-disposition"] == 'attachment; filename="K_hlkreis.xfmv"'
    back = _import(client, r.content).json()
    assert _graph(client, back["id"]) == _graph(client, created.json()["id"])
    assert {(e["source"], e["target"]) for e in _graph(client, back["id"])["edges"]} == {
        ("boiler", "turbine"), ("turbine", "gen"), ("gen", "boiler")}


def test_export_errors(client: TestClient) -> None:
    assert_problem(client.get("/v1/systems/nope/export"), 404)
    sid = _import(client).json()["id"]
    assert_problem(client.get(f"/v1/systems/{sid}/export", params={"format": "graphml"}), 422, ["query", "format"])


# --- tenants ----------------------------------------------------------------------------------

def test_tenants_see_only_their_imports(keyed_client: TestClient) -> None:
    acme, zeta = {"Authorization": "Bearer k-acme"}, {"X-API-Key": "k-zeta"}
    assert_problem(keyed_client.post("/v1/systems/import", content=COOLING, headers=XML), 401)
    r = keyed_client.post("/v1/systems/import", content=COOLING, headers={**XML, **acme})
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert keyed_client.get(f"/v1/systems/{sid}/export", headers=acme).status_code == 200
    assert_problem(keyed_client.get(f"/v1/systems/{sid}/export", headers=zeta), 404)
    assert_problem(keyed_client.get(f"/v1/systems/{sid}/export"), 401)
    assert keyed_client.get("/v1/systems", headers=zeta).json()["total"] == 0
    assert keyed_client.get("/v1/systems", headers=acme).json()["total"] == 1


# --- the real FMV files ------------------------------------------------------------------------

REAL = {"fmv_cup_noodles.xfmv": 12, "fmv_f1_pit_stop_wad_231.xfmv": 65,
        "framalytics_coloured_fram.xfmv": 12, "framalytics_simple_fram.xfmv": 8}


@pytest.mark.parametrize("name, count", sorted(REAL.items()))
def test_real_files_import_over_http(client: TestClient, shared_dir: Path, name: str, count: int) -> None:
    path = shared_dir / "fram-examples" / name
    if not path.is_file():
        pytest.skip(f"real FMV example {path} is absent")
    data = path.read_bytes()
    # independent read of the drawing: (source, target, aspect) of each <Aspect><Name>out|label|to|X</Name>
    drawn = set()
    for el in ET.fromstring(data).iter("Aspect"):
        parts = el.findtext("Name").split("|")
        drawn.add((f"f{parts[0]}", f"f{parts[-2]}", LETTERS[parts[-1]]))
    body = _import(client, data).json()
    graph = _graph(client, body["id"])
    found = {(e["source"], e["target"], a) for e in graph["edges"] for a in e["aspects"]}
    assert sum(len(e["aspects"]) for e in graph["edges"]) == len(found) == count
    assert found == drawn
    assert body["couplings"] == len(graph["edges"])
    assert all(math.isfinite(u["coupling_loss"]) for u in body["coupling"]["units"])
    back = _import(client, client.get(f"/v1/systems/{body['id']}/export").content).json()
    assert _graph(client, back["id"]) == graph


# --- the command line against the app ------------------------------------------------------------

def _cli(client: TestClient, argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = cli_main([*argv, "--url", "http://testserver", "--key", "k-acme"], transport=client._transport,
                    stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def test_cli_import_and_export_end_to_end(keyed_client: TestClient, tmp_path: Path) -> None:
    model, options, exported = tmp_path / "cooling.xfmv", tmp_path / "options.json", tmp_path / "out.xfmv"
    model.write_bytes(COOLING)
    options.write_text(json.dumps(OPTIONS), encoding="utf-8")
    code, out, err = _cli(keyed_client, ["import-xfmv", str(model), "--options", str(options)])
    assert (code, err) == (0, "")
    imported = json.loads(out)
    assert imported["name"] == "Cooling loop" and imported["units"] == 5
    code, out, err = _cli(keyed_client, ["export-xfmv", imported["id"], "-o", str(exported)])
    assert (code, err) == (0, "") and f"bytes to {exported}" in out
    code, out, _ = _cli(keyed_client, ["import-xfmv", str(exported)])
    assert code == 0
    acme = {"Authorization": "Bearer k-acme"}
    graphs = [keyed_client.get(f"/v1/systems/{sid}/graph", headers=acme).json()
              for sid in (imported["id"], json.loads(out)["id"])]
    assert graphs[0] == graphs[1]


def test_cli_reports_the_problem(keyed_client: TestClient, tmp_path: Path) -> None:
    model = tmp_path / "broken.xfmv"
    model.write_bytes(MALFORMED)
    code, out, err = _cli(keyed_client, ["import-xfmv", str(model)])
    assert (code, out) == (3, "")  # the server refused (docs/client.md: exit status)
    assert "HTTP 422" in err and "body.xfmv: malformed XML at line 3, column 26" in err
    code, _, err = _cli(keyed_client, ["export-xfmv", "missing", "-o", str(tmp_path / "x.xfmv")])
    assert code == 3 and "HTTP 404" in err
