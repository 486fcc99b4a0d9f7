"""Reading the FRAM drawing back: hexagons, their corners and the couplings' end points."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import pytest

UNIT_RE = re.compile(r'<g class="unit" data-unit-id="([^"]+)"[^>]*>.*?<polygon class="hex" points="([^"]+)"', re.S)
COUPLING_RE = re.compile(r'<path class="coupling" data-coupling="([^"]+)" data-aspect="([A-Z])" d="([^"]+)"')
NUM_RE = re.compile(r"-?\d+(?:\.\d+)?")

#: polygon vertex index of each aspect corner (vertices at 0°, 60°, … counter-clockwise from the right)
CORNER_INDEX = {"O": 0, "C": 1, "T": 2, "I": 3, "P": 4, "R": 5}


@dataclass
class Hexagon:
    uid: str
    corners: list[tuple[float, float]]

    @property
    def box(self) -> tuple[float, float, float, float]:
        xs = [x for x, _ in self.corners]
        ys = [y for _, y in self.corners]
        return min(xs), min(ys), max(xs), max(ys)


def hexagons(svg: str) -> dict[str, Hexagon]:
    out = {}
    for uid, pts in UNIT_RE.findall(svg):
        nums = [float(v) for v in NUM_RE.findall(pts)]
        out[uid] = Hexagon(uid, list(zip(nums[0::2], nums[1::2], strict=True)))
    return out


def couplings(svg: str) -> list[tuple[str, str, str, tuple[float, float], tuple[float, float]]]:
    """(source, target, aspect letter, first point, last point) of every coupling path."""
    out = []
    for key, aspect, d in COUPLING_RE.findall(svg):
        src, dst = key.replace("&gt;", ">").split("->")
        nums = [float(v) for v in NUM_RE.findall(d)]
        out.append((src, dst, aspect, (nums[0], nums[1]), (nums[-2], nums[-1])))
    return out


def overlapping(hexes: dict[str, Hexagon], gap: float = 0.0) -> list[tuple[str, str]]:
    """Pairs of hexagons whose bounding boxes (grown by ``gap``) intersect."""
    items = list(hexes.values())
    bad = []
    for i, a in enumerate(items):
        ax0, ay0, ax1, ay1 = a.box
        for b in items[i + 1:]:
            bx0, by0, bx1, by1 = b.box
            if ax0 < bx1 + gap and bx0 < ax1 + gap and ay0 < by1 + gap and by0 < ay1 + gap:
                bad.append((a.uid, b.uid))
    return bad


def check_drawing(client: Any, system_id: str, headers: dict[str, str] | None = None) -> str:
    """The drawing of a stored system's page, checked against its network: one hexagon per unit and
    one path per coupling, from the source's O corner to the target's receiving corner, no overlaps."""
    r = client.get(f"/ui/systems/{system_id}", headers=headers or {})
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    svg = r.text[r.text.index("<svg"):r.text.index("</svg>") + 6]
    graph = client.get(f"/v1/systems/{system_id}/graph", headers=headers or {}).json()
    hexes = hexagons(svg)
    assert sorted(hexes) == sorted(n["id"] for n in graph["nodes"])
    assert svg.count("data-unit-id=") == len(graph["nodes"])
    drawn = couplings(svg)
    assert sorted((s, t) for s, t, *_ in drawn) == sorted((e["source"], e["target"]) for e in graph["edges"])
    assert len(drawn) == len(graph["edges"])  # one element per edge
    for s, t, aspect, first, last in drawn:  # from the source's O corner to the target's receiving corner
        assert first == pytest.approx(hexes[s].corners[CORNER_INDEX["O"]], abs=0.11)
        assert last == pytest.approx(hexes[t].corners[CORNER_INDEX[aspect]], abs=0.11)
    assert overlapping(hexes, gap=10.0) == []
    return svg
