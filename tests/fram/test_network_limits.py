"""The edge rule through the label index (SPEC §2.1) and the network's size limits."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.fram import network
from app.fram.definition import INCOMING_ASPECTS, SystemDefinition, UnitDefinition
from app.fram.errors import NetworkTooLarge
from app.fram.labels import normalise_label
from app.fram.network import build_network, label_edges
from app.fram.xfmv import parse_xfmv, write_xfmv

#: spellings that normalise to the same few labels, and one that normalises to nothing
SPELLINGS = ["oil", " Oil ", "OIL", "steam", "Steam\tflow", "steam flow", "speed", "   "]


def pairwise_edges(units: list[UnitDefinition]) -> dict[tuple[str, str], dict[str, list[str]]]:
    """SPEC §2.1 word for word: every ordered pair of units, every incoming aspect."""
    edges = {}
    for src in units:
        out = {normalise_label(s) for s in src.output} - {""}
        for dst in units:
            if dst.id == src.id:
                continue
            shared, aspects = set(), []
            for aspect in INCOMING_ASPECTS:
                common = out & ({normalise_label(s) for s in getattr(dst, aspect)} - {""})
                if common:
                    shared |= common
                    aspects.append(aspect)
            if shared:
                edges[(src.id, dst.id)] = {"labels": sorted(shared), "aspects": sorted(aspects)}
    return edges


@st.composite
def unit_lists(draw: st.DrawFn) -> list[UnitDefinition]:
    n = draw(st.integers(min_value=1, max_value=7))
    units = []
    for k in range(n):
        unit = {"id": f"u{k}", "name": f"U{k}"}
        for aspect in ("output", *INCOMING_ASPECTS):
            unit[aspect] = draw(st.lists(st.sampled_from(SPELLINGS), max_size=3))
        units.append(UnitDefinition.model_validate(unit))
    return units


@settings(max_examples=200, deadline=None, derandomize=True)
@given(units=unit_lists())
def test_the_label_index_finds_the_pairwise_edges_in_the_same_order(units: list[UnitDefinition]) -> None:
    found = label_edges(units)
    expected = pairwise_edges(units)
    assert found == expected
    assert list(found) == list(expected)  # source, then target, in definition order


def complete(n: int) -> SystemDefinition:
    return SystemDefinition.model_validate({"name": "complete", "units": [
        {"id": f"u{i}", "name": f"u{i}", "output": [f"o{i}"], "input": [f"o{j}" for j in range(n) if j != i]}
        for i in range(n)]})


def test_a_network_at_each_limit_is_built_and_one_past_it_is_refused_naming_the_limit() -> None:
    defn = complete(5)  # 5 units, 20 couplings, 20 shared labels
    assert build_network(defn, max_units=5, max_couplings=20, max_shared_labels=20).number_of_edges() == 20
    cases = [({"max_units": 4}, "units", ["units"], "5 units exceed the limit of 4 per system"),
             ({"max_couplings": 19}, "couplings", ["units"], "more than 19 pairs of units"),
             ({"max_shared_labels": 19}, "shared_labels", ["units"], "more than 19 labels in all")]
    for limit, name, loc, msg in cases:
        with pytest.raises(NetworkTooLarge) as err:
            build_network(defn, **limit)
        assert err.value.limit == name
        assert err.value.errors[0]["loc"] == loc and msg in err.value.errors[0]["msg"]


def test_the_label_matching_stops_at_the_first_unit_past_the_coupling_limit(monkeypatch) -> None:
    """400 units all sharing one label imply 159,600 couplings; with a limit of 500 the search
    indexes the incoming labels (5 aspects × 400 units) and then reads the outputs of two units
    only (399 couplings, then 798), not of all 400."""
    calls: list[int] = []
    real = network._label_set
    monkeypatch.setattr(network, "_label_set", lambda labels: calls.append(1) or real(labels))
    units = [UnitDefinition.model_validate({"id": f"b{i}", "name": "b", "output": ["bus"], "input": ["bus"]})
             for i in range(400)]
    with pytest.raises(NetworkTooLarge):
        label_edges(units, max_couplings=500)
    assert len(calls) == 5 * 400 + 2
    calls.clear()
    assert len(label_edges(units[:30])) == 30 * 29
    assert len(calls) == 6 * 30


def test_an_xfmv_past_the_function_limit_is_refused_before_its_aspects_are_read() -> None:
    data = write_xfmv(complete(6), build_network(complete(6)))
    with pytest.raises(NetworkTooLarge) as err:
        parse_xfmv(data, max_functions=5)
    assert err.value.limit == "units" and err.value.errors[0]["loc"] == ["xfmv", "Functions"]
    with pytest.raises(NetworkTooLarge) as err:
        parse_xfmv(data, max_couplings=29)
    assert err.value.limit == "couplings" and err.value.errors[0]["loc"] == ["xfmv"]
    body, _ = parse_xfmv(data, max_functions=6, max_couplings=30)
    assert len(body["units"]) == 6
