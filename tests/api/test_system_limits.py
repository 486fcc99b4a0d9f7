"""Size limits of stored systems (docs/security.md, "Systems"): units, couplings and shared labels
per system, functions of an ``.xfmv`` import; each refused with a 422 naming the limit and the
field, before the network is built or analysed, and storing nothing."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from app.config import get_settings
from app.fram import network
from app.fram.definition import SystemDefinition
from app.fram.network import build_network
from app.fram.xfmv import write_xfmv
from app.services import systems as system_service
from bench.worst_case_systems import chain, complete
from tests.helpers import assert_problem


def as_xfmv(body: dict[str, Any]) -> bytes:
    defn = SystemDefinition.model_validate(body)
    return write_xfmv(defn, build_network(defn))


@pytest.fixture
def limits(monkeypatch: pytest.MonkeyPatch) -> Iterator[Callable[..., None]]:
    """Set system size limits (settings) for the running app."""
    def set_limits(**values: int) -> None:
        for name, value in values.items():
            monkeypatch.setenv(name.upper(), str(value))
        get_settings.cache_clear()

    yield set_limits
    get_settings.cache_clear()


@pytest.fixture
def analyses(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Counts the coupling analyses the service runs (one per stored system)."""
    calls: list[int] = []
    real = system_service.analyse

    def counted(*args: Any, **kwargs: Any) -> Any:
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(system_service, "analyse", counted)
    return calls


def _total(client: Any) -> int:
    return client.get("/v1/systems").json()["total"]


def test_a_chain_of_2000_units_is_refused_at_the_unit_limit_before_any_work(client, monkeypatch, analyses):
    matched: list[int] = []
    real = network.label_edges
    monkeypatch.setattr(network, "label_edges", lambda *a, **k: matched.append(1) or real(*a, **k))
    body = assert_problem(client.post("/v1/systems", json=chain(2000)), 422, ["body", "units"])
    assert body["errors"][0]["msg"] == "2,000 units exceed the limit of 500 per system (MAX_SYSTEM_UNITS)"
    assert _total(client) == 0 and analyses == [] and matched == []  # no label was matched
    assert client.post("/v1/systems", json=chain(500)).status_code == 201  # the default limit itself is allowed
    assert matched == [1]


def test_the_unit_limit_is_a_setting(client, limits):
    limits(max_system_units=10)
    assert client.post("/v1/systems", json=chain(10)).status_code == 201
    body = assert_problem(client.post("/v1/systems", json=chain(11)), 422, ["body", "units"])
    assert "11 units exceed the limit of 10 per system (MAX_SYSTEM_UNITS)" in body["detail"]
    assert _total(client) == 1


def test_a_complete_graph_past_the_coupling_limit_is_refused_while_its_labels_are_matched(client, analyses):
    """80 units feeding one another imply 6,320 couplings, past the default 5,000; 71 (4,970) are stored."""
    body = assert_problem(client.post("/v1/systems", json=complete(80)), 422, ["body", "units"])
    assert body["errors"][0]["msg"] == ("the units' aspect labels couple more than 5,000 pairs of units; "
                                        "the limit is 5,000 couplings per system (MAX_SYSTEM_COUPLINGS)")
    assert _total(client) == 0 and analyses == []
    r = client.post("/v1/systems", json=complete(71))
    assert r.status_code == 201, r.text
    assert r.json()["couplings"] == 71 * 70


def test_coupling_overrides_past_the_coupling_limit_are_refused_at_couplings(client, limits, analyses):
    limits(max_system_couplings=5)
    body = chain(6)  # 5 couplings from the labels: at the limit
    assert client.post("/v1/systems", json=body).status_code == 201
    body["couplings"] = [{"source": "c0", "target": "c5"}]
    problem = assert_problem(client.post("/v1/systems", json=body), 422, ["body", "couplings"])
    assert "6 couplings; the limit is 5 per system (MAX_SYSTEM_COUPLINGS)" in problem["detail"]
    body["couplings"].append({"source": "c0", "target": "c1", "remove": True})  # back to 5
    assert client.post("/v1/systems", json=body).status_code == 201
    assert _total(client) == 2 and len(analyses) == 2


def test_labels_shared_past_the_limit_are_refused(client, limits, analyses):
    """Each coupling stores the labels it shares: 4 units sharing 10 labels each way store 120."""
    limits(max_system_shared_labels=100)
    labels = [f"signal {k}" for k in range(10)]
    body = {"name": "bus", "units": [{"id": f"b{i}", "name": f"b{i}", "output": labels, "input": labels}
                                     for i in range(4)]}
    problem = assert_problem(client.post("/v1/systems", json=body), 422, ["body", "units"])
    assert "more than 100 labels in all; the limit is 100 (MAX_SYSTEM_SHARED_LABELS)" in problem["detail"]
    body["units"] = body["units"][:3]  # 6 couplings × 10 labels = 60
    assert client.post("/v1/systems", json=body).status_code == 201
    assert _total(client) == 1 and len(analyses) == 1


def bare_functions(n: int) -> bytes:
    """An ``.xfmv`` document of ``n`` functions with no aspects."""
    functions = "".join(f"<Function><IDNr>{i}</IDNr><IDName>function {i}</IDName></Function>" for i in range(n))
    return f"<FM><Functions>{functions}</Functions></FM>".encode()


def test_an_xfmv_of_5000_functions_is_refused_before_its_functions_are_read(client, analyses):
    data = bare_functions(5000)
    r = client.post("/v1/systems/import", content=data, headers={"Content-Type": "application/xml"})
    body = assert_problem(r, 422, ["body", "xfmv", "Functions"])
    assert body["errors"][0]["msg"] == ("the file has 5,000 functions, more than the 500 units a system may have "
                                        "(each function becomes a unit) (MAX_SYSTEM_UNITS)")
    assert _total(client) == 0 and analyses == []
    r = client.post("/v1/systems/import", content=as_xfmv(chain(500)), headers={"Content-Type": "application/xml"})
    assert r.status_code == 201, r.text


def test_an_xfmv_whose_names_couple_too_many_functions_is_refused(client, limits, analyses):
    limits(max_system_couplings=20)
    r = client.post("/v1/systems/import", content=as_xfmv(complete(6)), headers={"Content-Type": "application/xml"})
    assert r.status_code == 422 and _total(client) == 0  # 30 couplings
    body = assert_problem(r, 422, ["body", "xfmv"])
    assert "couple more than 20 pairs of functions; the limit is 20 couplings per system (MAX_SYSTEM_COUPLINGS)" \
        in body["detail"]
    r = client.post("/v1/systems/import", content=as_xfmv(complete(5)), headers={"Content-Type": "application/xml"})
    assert r.status_code == 201, r.text
    assert analyses == [1]


@pytest.mark.parametrize("options", [
    "[" * 100_000,
    '{"name": ' + "[" * 100_000 + "]" * 100_000 + "}",
    '{"couplings": ' + "[" * 5_000 + "]" * 5_000 + "}",
], ids=["bare", "under-name", "under-couplings"])
@pytest.mark.parametrize("as_file", [True, False], ids=["file-part", "form-field"])
def test_deep_json_in_the_options_part_is_a_422_at_options(client, options: str, as_file: bool, analyses):
    data = as_xfmv(chain(3))
    files: dict[str, Any] = {"file": ("c.xfmv", data, "application/xml")}
    form = None
    if as_file:
        files["options"] = ("options.json", options.encode(), "application/json")
    else:
        form = {"options": options}
    body = assert_problem(client.post("/v1/systems/import", files=files, data=form), 422, ["body", "options"])
    assert body["errors"] == [{"loc": ["body", "options"], "msg": "options is JSON nested too deeply to decode"}]
    assert _total(client) == 0 and analyses == []
    ok = client.post("/v1/systems/import", files={"file": ("c.xfmv", data, "application/xml"),
                                                  "options": ("o.json", json.dumps({"name": "c"}).encode(),
                                                              "application/json")})
    assert ok.status_code == 201, ok.text
