"""The FRAM drawing's geometry (app/ui/fram_geometry.py, app/ui/routing.py): couplings routed around the
hexagons they do not connect, one path per aspect a coupling enters with its arrowhead's tip on the
aspect's circle, labels on the lines, and the FRAM Model Visualiser's positions kept."""

from __future__ import annotations

import math
import re
import time
from itertools import pairwise
from pathlib import Path
from typing import Any

import pytest

from app.fram.analysis import analyse
from app.fram.definition import SystemDefinition
from app.fram.graph_export import graph_json
from app.fram.network import build_network
from app.fram.xfmv import load_xfmv
from app.ui.fram_geometry import CORNER_R, fmv_scale
from app.ui.fram_svg import fram_svg
from app.ui.routing import Router
from tests.factories import steam_turbine
from tests.ui.svg_geometry import (
    CORNER_INDEX,
    arrow_tip_offset,
    behind_hexagons,
    couplings,
    crosses,
    expected_paths,
    hexagons,
    overlapping,
)
from tests.ui.systems import feedwater_train, random_system

EXAMPLES = Path("/work/shared/fram-examples")


def draw(body: dict[str, Any] | SystemDefinition) -> tuple[str, dict[str, Any]]:
    """(the drawing, the graph JSON) of a definition, analysed as the service stores it."""
    defn = body if isinstance(body, SystemDefinition) else SystemDefinition.model_validate(body)
    network = build_network(defn)
    graph = graph_json(network)
    return fram_svg(defn.model_dump(mode="json", by_alias=True), analyse(defn, network), graph), graph


def grid_system(rows: int, cols: int) -> dict[str, Any]:
    """A grid of units: each feeds the next in its row (into I) and the one below it (into C), and
    the first of each row feeds the last of the row (a long coupling across the row, into P)."""
    units = []
    for r in range(rows):
        for c in range(cols):
            u: dict[str, Any] = {"id": f"g{r}_{c}", "name": f"cell {r} {c}", "output": [f"o{r}_{c}"],
                                 "input": [], "control": [], "precondition": []}
            if c:
                u["input"].append(f"o{r}_{c - 1}")
            if r:
                u["control"].append(f"o{r - 1}_{c}")
            if c == cols - 1 and cols > 2:
                u["precondition"].append(f"o{r}_0")
            units.append(u)
    return {"name": f"grid-{rows}x{cols}", "units": units}


def multi_aspect_system() -> dict[str, Any]:
    """One coupling into three aspects of one unit (its label in its I, P and C), and others."""
    return {"name": "multi-aspect", "units": [
        {"id": "a", "name": "supply", "output": ["power"]},
        {"id": "b", "name": "regulate", "output": ["setpoint"], "input": ["power"]},
        {"id": "c", "name": "operate", "output": ["product"], "input": ["power"], "precondition": ["Power"],
         "control": ["power", "setpoint"]},
        {"id": "d", "name": "inspect", "input": ["product"], "resource": ["power"]},
    ]}


def _distance(p: tuple[float, float], line: list[tuple[float, float]]) -> float:
    """The distance from a point to a polyline."""
    best = math.inf
    for a, b in pairwise(line):
        dx, dy = b[0] - a[0], b[1] - a[1]
        n = dx * dx + dy * dy
        t = 0.0 if n == 0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / n))
        best = min(best, math.dist(p, (a[0] + t * dx, a[1] + t * dy)))
    return best


def test_a_coupling_into_several_aspects_is_drawn_to_each_with_its_arrow_on_the_circle() -> None:
    svg, graph = draw(multi_aspect_system())
    drawn = couplings(svg)
    assert sorted((c.source, c.target, c.aspect) for c in drawn) == expected_paths(graph)
    into_c = sorted(c.aspect for c in drawn if (c.source, c.target) == ("a", "c"))
    assert into_c == ["C", "I", "P"]
    hexes = hexagons(svg)
    assert arrow_tip_offset(svg) == 0.0  # the marker's reference point is its tip: the tip is the path's end
    for c in drawn:
        centre = hexes[c.target].corners[CORNER_INDEX[c.aspect]]
        assert math.dist(c.last, centre) == pytest.approx(CORNER_R, abs=1.0), (c.source, c.target, c.aspect)
        # it comes in from outside the circle: the point before the tip is farther from the centre
        assert math.dist(c.points[-2], centre) > CORNER_R
    # each path carries its own labels on its line, halfway along it
    labels = re.findall(r'<text class="coupling-label" data-coupling="a-&gt;c" data-aspect="([A-Z])" '
                        r'x="([^"]+)" y="([^"]+)">([^<]*)</text>', svg)
    assert sorted(a for a, *_ in labels) == ["C", "I", "P"]
    assert {text for *_, text in labels} == {"power"}
    for aspect, x, y, _ in labels:
        line = next(c for c in drawn if (c.source, c.target, c.aspect) == ("a", "c", aspect))
        assert _distance((float(x), float(y) - 3.5), line.points) < 1.0


@pytest.mark.parametrize("body", [steam_turbine(), feedwater_train(), grid_system(4, 5), grid_system(3, 9),
                                  random_system(30, 3, extra_edges=2)],
                         ids=["steam-turbine", "feed-water", "grid-4x5", "grid-3x9", "random-30"])
def test_no_coupling_passes_behind_a_hexagon_it_does_not_connect(body: dict[str, Any]) -> None:
    svg, graph = draw(body)
    assert behind_hexagons(svg) == []
    assert sorted((c.source, c.target, c.aspect) for c in couplings(svg)) == expected_paths(graph)
    assert overlapping(hexagons(svg), gap=10.0) == []


def test_the_check_finds_a_coupling_behind_a_hexagon() -> None:
    """The geometry the tests rely on: a line through a hexagon is caught, one beside it is not."""
    svg, _ = draw(grid_system(2, 3))
    h = hexagons(svg)["g0_1"]
    (x0, y0, x1, y1) = h.box
    mid = (y0 + y1) / 2
    assert crosses([(x0 - 50, mid), (x1 + 50, mid)], h)
    assert not crosses([(x0 - 50, y0 - 5), (x1 + 50, y0 - 5)], h)
    assert crosses([(x0 + 2, y0 - 20), (x0 + 30, mid)], h)


def test_the_router_goes_round_a_wall_of_hexagons() -> None:
    """A column of five hexagons between two points: the route keeps clear of all of them."""
    centres = {f"w{k}": (300.0, 100.0 + 110.0 * k) for k in range(5)}
    centres |= {"s": (100.0, 320.0), "t": (500.0, 320.0)}
    router = Router(centres, r_block=73.0, r_hit=59.5)
    route = router.route((158.0, 320.0), (1.0, 0.0), (442.0, 320.0), (-1.0, 0.0))
    assert route is not None and route[0] == (158.0, 320.0) and route[-1] == (442.0, 320.0)
    assert not router.crosses(route, ("s", "t"))
    assert router.crosses([(158.0, 320.0), (442.0, 320.0)], ("s", "t"))  # the straight line would not do
    with pytest.raises(ValueError):
        Router(centres, r_block=0.0, r_hit=1.0)


@pytest.mark.slow  # over 3 s of CPU (3.4 s measured)
def test_the_drawing_at_the_limits_is_routed_in_reasonable_time() -> None:
    """200 units and about 1,000 couplings: drawn, routed and checked within a minute on the test machine."""
    body = random_system(200, 5, extra_edges=8)
    t0 = time.monotonic()
    svg, graph = draw(body)
    assert time.monotonic() - t0 < 60.0
    assert len(couplings(svg)) == len(expected_paths(graph))


def _example(name: str) -> bytes:
    path = EXAMPLES / name
    if not path.is_file():
        pytest.skip(f"{path} is absent (the FMV example files are not part of the repository)")
    return path.read_bytes()


@pytest.mark.parametrize("name", ["fmv_f1_pit_stop_wad_231.xfmv", "fmv_cup_noodles.xfmv",
                                  "framalytics_coloured_fram.xfmv"])
def test_a_model_imported_with_fmv_positions_keeps_them(name: str) -> None:
    """The hexagons' centres are the file's positions under one scale and shift: the same order across
    and down the page, the same relative positions; the couplings go round the hexagons."""
    defn, _ = load_xfmv(_example(name))
    svg, graph = draw(defn)
    assert 'data-layout="file"' in svg
    file_pos = {u["id"]: (float(u["metadata"]["fram:x"]), float(u["metadata"]["fram:y"]))
                for u in defn.model_dump(mode="json", by_alias=True)["units"]}
    drawn = {uid: h.centre for uid, h in hexagons(svg).items()}
    assert sorted(drawn) == sorted(file_pos)
    scale = fmv_scale(file_pos)
    assert scale is not None and scale >= 1.0
    ids = sorted(file_pos)
    base = ids[0]
    for uid in ids[1:]:  # relative to one unit, every other is where the file puts it, scaled
        for k in (0, 1):
            want = (file_pos[uid][k] - file_pos[base][k]) * scale
            assert drawn[uid][k] - drawn[base][k] == pytest.approx(want, abs=0.2), (uid, k)
    for k in (0, 1):  # and so the order across and down the page is the file's
        by_file = sorted(ids, key=lambda u: (file_pos[u][k], u))
        assert all(drawn[a][k] <= drawn[b][k] + 0.2 for a, b in pairwise(by_file))
    assert overlapping(hexagons(svg), gap=10.0) == []
    assert behind_hexagons(svg) == []
    assert sorted((c.source, c.target, c.aspect) for c in couplings(svg)) == expected_paths(graph)


def test_positions_that_stack_units_fall_back_to_the_layered_layout() -> None:
    body = feedwater_train()
    for u in body["units"]:
        u["metadata"] = {"fram:x": "10", "fram:y": "10"}
    svg, _ = draw(body)
    assert 'data-layout="layered"' in svg
    assert fmv_scale({"a": (0.0, 0.0), "b": (0.0, 0.0)}) is None
    assert fmv_scale({"a": (0.0, 0.0), "b": (500.0, 0.0)}) == 1.0


def test_a_bound_assets_badge_sits_on_its_unit_and_links_to_its_page(client) -> None:
    """The page is kept per revision, the badges are put in at every request: a new asset shows at once,
    signed by its health, with its page linked."""
    from tests.factories import asset_body

    sid = client.post("/v1/systems", json=steam_turbine()).json()["id"]
    before = client.get(f"/ui/systems/{sid}").text
    assert "asset-badge" not in before and '<g class="unit-assets" data-unit-assets="f4"' in before
    body = asset_body("badge rotor", system_id=sid)
    body["components"][0]["unit_id"] = "f4"
    aid = client.post("/v1/assets", json=body).json()["id"]
    html = client.get(f"/ui/systems/{sid}").text
    slot = re.search(r'<g class="unit-assets" data-unit-assets="f4"[^>]*>(.*?)</g>', html, re.S)
    assert slot is not None
    badge = re.search(r'<a class="asset-badge" href="([^"]+)" data-asset-id="([^"]+)" data-health="([a-z]+)" '
                      r'aria-label="([^"]+)">', slot.group(1))
    assert badge is not None
    assert badge.group(1) == f"/ui/assets/{aid}" and badge.group(2) == aid
    assert badge.group(3) == "uninspected"  # no reading yet: the prior's figures
    assert "badge rotor (c1)" in badge.group(4) and "never inspected" in badge.group(4)
    assert html.count("asset-badge") == 1  # on f4 alone
    data = re.search(r'<script type="application/json" id="bound-assets">(.*?)</script>', html).group(1)
    assert '"asset_id":"' + aid + '"' in data
    other = client.get(f"/ui/fragments/systems/{sid}").text  # the fragment carries it too
    assert f'href="/ui/assets/{aid}"' in other
