"""Fast tests of the worst-case systems section's request bodies (bench/worst_case_systems.py):
each is the size it is reported as. No benchmark is run."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from app.fram.definition import SystemDefinition
from app.fram.network import build_network
from bench import worst_case_systems as W


def _network(body):
    return build_network(SystemDefinition.model_validate(body))


def test_random_couplings_have_exactly_the_couplings_asked_for():
    g = _network(W.random_couplings(60, 700, seed=1))
    assert g.number_of_nodes() == 60 and g.number_of_edges() == 700
    assert W.random_couplings(60, 700, seed=1) == W.random_couplings(60, 700, seed=1)
    with pytest.raises(ValueError):
        W.random_couplings(5, 21)


def test_the_largest_complete_graph_within_a_coupling_limit():
    assert W.largest_complete_within(5000) == 71  # 4,970 couplings; 72 units would have 5,112
    assert W.largest_complete_within(2) == 2 and W.largest_complete_within(1) == 1
    assert _network(W.complete(6)).number_of_edges() == 30
    assert _network(W.chain(9)).number_of_edges() == 8


def test_the_bare_xfmv_has_the_functions_and_nothing_else():
    root = ET.fromstring(W.bare_functions(12))
    assert len(root.findall("Functions/Function")) == 12 and len(root) == 1
