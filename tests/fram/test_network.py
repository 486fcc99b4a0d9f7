"""Edge rule and coupling overrides (SPEC §2.1)."""

import pytest

from app.fram import validate_definition as exported_validate
from app.fram.definition import CouplingOverride, SystemDefinition
from app.fram.errors import DefinitionError
from app.fram.network import build_network, validate_definition


def test_label_edges(small: dict) -> None:
    g = build_network(SystemDefinition.model_validate(small))
    assert list(g.nodes) == ["a", "b", "c", "d"]
    assert sorted(g.edges) == [("a", "b"), ("a", "c"), ("b", "c"), ("c", "a")]
    assert g.edges["a", "c"] == {"weight": 1.0, "labels": ["x"], "aspects": ["precondition"]}
    assert g.nodes["a"] == {"name": "A", "subsystem": None, "component": None}


def test_labels_match_after_normalisation_and_no_self_loops() -> None:
    d = SystemDefinition.model_validate({"name": "n", "units": [
        {"id": "p", "name": "P", "output": ["  Lube\tOIL  supply", "Speed"], "input": ["speed"]},
        {"id": "q", "name": "Q", "resource": ["lube oil supply"], "control": ["SPEED "], "time": ["lube oil supply"]},
    ]})
    g = build_network(d)
    assert list(g.edges) == [("p", "q")]
    assert g.edges["p", "q"]["labels"] == ["lube oil supply", "speed"]
    assert g.edges["p", "q"]["aspects"] == ["control", "resource", "time"]


def test_aspect_weights_take_max_over_entered_aspects(small: dict) -> None:
    small["units"][1]["precondition"] = ["x"]  # a -> b now enters input and precondition
    small["aspect_weights"] = {"input": 0.4, "precondition": 0.7, "control": 0.3}
    g = build_network(SystemDefinition.model_validate(small))
    assert g.edges["a", "b"]["weight"] == 0.7
    assert g.edges["a", "c"]["weight"] == 0.7
    assert g.edges["b", "c"]["weight"] == 0.4
    assert g.edges["c", "a"]["weight"] == 0.3


def test_aspect_missing_from_table_weighs_one(small: dict) -> None:
    small["aspect_weights"] = {"input": 0.4}
    g = build_network(SystemDefinition.model_validate(small))
    assert g.edges["a", "c"]["weight"] == 1.0 and g.edges["a", "b"]["weight"] == 0.4


def test_overrides_add_remove_reweight_in_order(small: dict) -> None:
    small["couplings"] = [
        {"source": "d", "target": "a"},                  # add, default weight 1.0
        {"source": "a", "target": "d", "weight": 0.25},  # add with weight
        {"source": "b", "target": "c", "remove": True},  # remove
        {"source": "a", "target": "c", "weight": 0.5},   # re-weight keeps labels
    ]
    g = build_network(SystemDefinition.model_validate(small))
    assert g.edges["d", "a"] == {"weight": 1.0, "labels": [], "aspects": []}
    assert g.edges["a", "d"]["weight"] == 0.25
    assert not g.has_edge("b", "c")
    assert g.edges["a", "c"] == {"weight": 0.5, "labels": ["x"], "aspects": ["precondition"]}


def test_remove_then_readd(small: dict) -> None:
    small["couplings"] = [{"source": "b", "target": "c", "remove": True}, {"source": "b", "target": "c", "weight": 0.3}]
    g = build_network(SystemDefinition.model_validate(small))
    assert g.edges["b", "c"] == {"weight": 0.3, "labels": [], "aspects": []}


def test_removing_missing_edge_is_an_error(small: dict) -> None:
    small["couplings"] = [{"source": "a", "target": "b", "weight": 0.5},
                          {"source": "b", "target": "a", "remove": True},
                          {"source": "d", "target": "c", "remove": True}]
    d = SystemDefinition.model_validate(small)
    with pytest.raises(DefinitionError) as exc:
        validate_definition(d)
    assert exc.value.errors[0]["loc"] == ["couplings", 1]
    assert "b -> a" in exc.value.errors[0]["msg"]
    assert [e["loc"] for e in exc.value.errors] == [["couplings", 1], ["couplings", 2]]
    assert isinstance(exc.value, ValueError)
    with pytest.raises(DefinitionError):
        exported_validate(d)


def test_removing_same_edge_twice_is_an_error(small: dict) -> None:
    removal = {"source": "a", "target": "b", "remove": True}
    small["couplings"] = [removal, dict(removal)]
    with pytest.raises(DefinitionError) as exc:
        build_network(SystemDefinition.model_validate(small))
    assert exc.value.errors == [{"loc": ["couplings", 1], "msg": exc.value.errors[0]["msg"]}]


def test_unknown_unit_in_unvalidated_model_is_reported(small: dict) -> None:
    d = SystemDefinition.model_validate(small)
    d.couplings = [CouplingOverride(source="a", target="nope")]  # assignment bypasses the field validator
    with pytest.raises(DefinitionError) as exc:
        build_network(d)
    assert exc.value.errors[0]["loc"] == ["couplings", 0] and "'nope'" in exc.value.errors[0]["msg"]


def test_definition_error_needs_errors() -> None:
    with pytest.raises(ValueError):
        DefinitionError([])
