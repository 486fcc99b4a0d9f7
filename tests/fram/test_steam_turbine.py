"""The shipped steam-turbine example (examples/steam_turbine.json)."""

import json
from pathlib import Path

import networkx as nx
import numpy as np
import pytest

from app.fram.analysis import analyse
from app.fram.definition import SystemDefinition
from app.fram.network import build_network, validate_definition
from app.fram.report import main, markdown_report

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "steam_turbine.json"


@pytest.fixture(scope="module")
def defn() -> SystemDefinition:
    return SystemDefinition.model_validate(json.loads(EXAMPLE.read_text(encoding="utf-8")))


def test_structure(defn: SystemDefinition) -> None:
    assert defn.name == "steam-turbine"
    assert [u.id for u in defn.units] == [f"f{k}" for k in range(1, 14)]
    assert {u.subsystem for u in defn.units} == {"turbine body", "water supply", "lubrication"}
    comps = {u.id: u.component for u in defn.units}
    assert comps["f4"] == "rotor" and comps["f11"] == "main oil tank"
    assert {"rotor", "guide vane", "thrust bearing", "shaft", "exhaust cylinder", "manual drain valve",
            "gas regulating valve", "main oil tank", "oil pump", "oil cooler", "oil filter"} <= set(comps.values())
    validate_definition(defn)
    g = build_network(defn)
    assert nx.is_weakly_connected(g)
    assert sum(1 for *_, d in g.edges(data=True) if d["labels"]) >= 20  # mostly label-implied


def test_f4_and_f11_most_variable(defn: SystemDefinition) -> None:
    res = analyse(defn)
    ranked = sorted(res["units"], key=lambda u: -u["variability"])
    assert {ranked[0]["id"], ranked[1]["id"]} == {"f4", "f11"}
    # independent check of f4's A_i from the AHP formulas
    w = np.array([2.0, 1.0]) / 3.0  # [[1, 2], [1/2, 1]]: geometric means sqrt(2), sqrt(1/2)
    s = np.array(defn.ahp.states)
    g = np.prod(s, axis=1) ** 0.25
    omega = g / g.sum()
    f4 = defn.units[3]
    expected = w[0] * np.dot(f4.variability.timing, omega) + w[1] * np.dot(f4.variability.precision, omega)
    by_id = {u["id"]: u for u in res["units"]}
    assert by_id["f4"]["variability"] == pytest.approx(expected, rel=1e-12)


def test_analysis_runs_and_is_consistent(defn: SystemDefinition) -> None:
    res = analyse(defn)
    json.dumps(res)
    assert res["ahp"]["consistency_ratio"]["dimensions"] == 0.0
    assert 0.0 < res["ahp"]["consistency_ratio"]["states"] < 0.1
    assert sum(u["coupling_index"] for u in res["units"]) == pytest.approx(1.0)
    assert sum(u["pagerank"] for u in res["units"]) == pytest.approx(1.0)


def test_report(defn: SystemDefinition, capsys: pytest.CaptureFixture[str]) -> None:
    text = markdown_report(defn)
    assert text.count("\n| f") == 13
    assert main([str(EXAMPLE)]) == 0
    assert capsys.readouterr().out == text
    assert main([]) == 2
