"""The layered layout's work grows with the units and couplings (app/ui/layered_drawing.py, step 3)."""

from __future__ import annotations

import networkx as nx
import pytest

from app.ui import layered_drawing
from app.ui.layered_drawing import layered_layout
from app.ui.page_cache import PageCache

PER_BAND = 7


def long_edges(n: int) -> nx.DiGraph:
    """A chain of ``n`` units (``n`` columns, so ``n / 7`` bands) and an edge from the first unit
    to every other: the edges span up to ``n − 1`` columns."""
    g = nx.DiGraph()
    g.add_nodes_from(f"c{i}" for i in range(n))
    g.add_edges_from((f"c{i}", f"c{i + 1}") for i in range(n - 1))
    g.add_edges_from(("c0", f"c{i}") for i in range(2, n))
    return g


def _items_spaced(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Sizes of the rows the layout spaces out (units and waypoints, every round)."""
    sizes: list[int] = []
    real = layered_drawing._separate

    def counted(ideal: list[float], gaps: list[float]) -> list[float]:
        sizes.append(len(ideal))
        return real(ideal, gaps)

    monkeypatch.setattr(layered_drawing, "_separate", counted)
    return sizes


def test_no_edge_holds_waypoints_outside_its_two_bands(monkeypatch: pytest.MonkeyPatch) -> None:
    """An edge within a band has a waypoint in every column it crosses, one into a later band none
    drawn; each holds at most 2·(7 − 1), so the items spaced per round stay below units +
    12·couplings (1,964 here, where the columns the edges cross add up to 3,081)."""
    n = 80
    g = long_edges(n)
    sizes = _items_spaced(monkeypatch)
    lay = layered_layout(g, dx=100.0, dy=80.0)
    assert sorted(p.layer for p in lay.nodes.values()) == list(range(n))
    for (u, v), points in lay.waypoints.items():
        same_band = lay.nodes[u].band == lay.nodes[v].band
        assert len(points) == (lay.nodes[v].layer - lay.nodes[u].layer - 1 if same_band else 0)
    rounds = 16  # eight relaxations, each down and up
    assert sum(sizes) <= rounds * (n + 2 * (PER_BAND - 1) * g.number_of_edges())


def test_the_page_cache_drops_the_least_recently_used_past_its_bounds() -> None:
    cache = PageCache(max_entries=2, max_characters=10)
    cache.put("a", "aaaa")
    cache.put("b", "bbbb")
    assert cache.get("a") == "aaaa"  # a is now the most recently used
    cache.put("c", "cccc")  # three entries: b goes
    assert cache.get("b") is None and cache.get("a") == "aaaa" and cache.get("c") == "cccc"
    cache.put("d", "dddddddd")  # 16 characters: a and c go
    assert len(cache) == 1 and cache.get("d") == "dddddddd"
    cache.put("e", "e" * 11)  # larger than the whole cache: not kept, nothing dropped
    assert cache.get("e") is None and cache.get("d") == "dddddddd"
    cache.put("d", "dd")  # replaced, counted once
    cache.put("f", "f" * 8)
    assert cache.get("d") == "dd" and cache.get("f") == "f" * 8
    with pytest.raises(ValueError):
        PageCache(max_entries=-1)
