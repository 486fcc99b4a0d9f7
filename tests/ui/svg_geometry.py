"""Reading the FRAM drawing back: hexagons, their corners, the couplings' paths and their end points."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import pytest

UNIT_RE = re.compile(r'<g class="unit" data-unit-id="([^"]+)"[^>]*>.*?<polygon class="hex" points="([^"]+)"', re.S)
COUPLING_RE = re.compile(r'<path class="coupling" data-coupling="([^"]+)" data-aspect="([A-Z])" d="([^"]+)"')
MARKER_RE = re.compile(r'<marker id="arrow" viewBox="[^"]*" refX="([^"]+)" refY="([^"]+)"[^>]*><path d="([^"]+)"')
NUM_RE = re.compile(r"-?\d+(?:\.\d+)?")
CMD_RE = re.compile(r"([MLQC])([^MLQC]*)")

#: polygon vertex index of each aspect corner (vertices at 0°, 60°, … counter-clockwise from the right)
CORNER_INDEX = {"O": 0, "C": 1, "T": 2, "I": 3, "P": 4, "R": 5}
ASPECT_LETTER = {"input": "I", "precondition": "P", "resource": "R", "control": "C", "time": "T"}
#: the radius of an aspect's circle (app/ui/fram_geometry.py CORNER_R)
CORNER_R = 9.0

Point = tuple[float, float]


@dataclass
class Hexagon:
    uid: str
    corners: list[Point]

    @property
    def box(self) -> tuple[float, float, float, float]:
        xs = [x for x, _ in self.corners]
        ys = [y for _, y in self.corners]
        return min(xs), min(ys), max(xs), max(ys)

    @property
    def centre(self) -> Point:
        return (sum(x for x, _ in self.corners) / 6, sum(y for _, y in self.corners) / 6)


@dataclass
class Coupling:
    source: str
    target: str
    aspect: str
    #: the path flattened to a polyline (curves cut into 32 straight pieces each)
    points: list[Point]

    @property
    def first(self) -> Point:
        return self.points[0]

    @property
    def last(self) -> Point:
        return self.points[-1]


def hexagons(svg: str) -> dict[str, Hexagon]:
    out = {}
    for uid, pts in UNIT_RE.findall(svg):
        nums = [float(v) for v in NUM_RE.findall(pts)]
        out[uid] = Hexagon(uid, list(zip(nums[0::2], nums[1::2], strict=True)))
    return out


def flatten(d: str, pieces: int = 32) -> list[Point]:
    """An SVG path of M, L, Q and C commands (absolute) as a polyline."""
    out: list[Point] = []
    for cmd, args in CMD_RE.findall(d):
        v = [float(x) for x in NUM_RE.findall(args)]
        p = list(zip(v[0::2], v[1::2], strict=True))
        if cmd in "ML":
            out.extend(p)
        elif cmd == "Q":
            (ax, ay), (bx, by), (cx, cy) = out[-1], p[0], p[1]
            for k in range(1, pieces + 1):
                t = k / pieces
                out.append(((1 - t) ** 2 * ax + 2 * (1 - t) * t * bx + t * t * cx,
                            (1 - t) ** 2 * ay + 2 * (1 - t) * t * by + t * t * cy))
        else:
            for i in range(0, len(p), 3):
                p0, p1, p2, p3 = out[-1], p[i], p[i + 1], p[i + 2]
                for k in range(1, pieces + 1):
                    t = k / pieces
                    a, b, c, e = (1 - t) ** 3, 3 * (1 - t) ** 2 * t, 3 * (1 - t) * t * t, t ** 3
                    out.append((a * p0[0] + b * p1[0] + c * p2[0] + e * p3[0],
                                a * p0[1] + b * p1[1] + c * p2[1] + e * p3[1]))
    return out


def couplings(svg: str) -> list[Coupling]:
    """Every coupling path of the drawing, one per aspect a coupling enters."""
    out = []
    for key, aspect, d in COUPLING_RE.findall(svg):
        src, dst = key.replace("&gt;", ">").split("->")
        out.append(Coupling(src, dst, aspect, flatten(d)))
    return out


def _cross(o: Point, a: Point, b: Point) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def segments_meet(p: Point, q: Point, a: Point, b: Point) -> bool:
    """Whether the segments pq and ab cross (touching at an end counts)."""
    d1, d2, d3, d4 = _cross(a, b, p), _cross(a, b, q), _cross(p, q, a), _cross(p, q, b)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 and d2 and d3 and d4:
        return True
    return False


def inside(pt: Point, hexagon: Hexagon) -> bool:
    """Whether ``pt`` lies strictly inside the (convex) hexagon."""
    c = hexagon.corners
    signs = [_cross(c[i], c[(i + 1) % 6], pt) for i in range(6)]
    return all(s > 0 for s in signs) or all(s < 0 for s in signs)


def crosses(points: list[Point], hexagon: Hexagon) -> bool:
    """Whether a polyline enters the hexagon: a point inside it, or a segment cutting one of its edges."""
    x0, y0, x1, y1 = hexagon.box
    for p, q in zip(points, points[1:], strict=False):
        if max(p[0], q[0]) < x0 or min(p[0], q[0]) > x1 or max(p[1], q[1]) < y0 or min(p[1], q[1]) > y1:
            continue
        if inside(p, hexagon) or inside(q, hexagon):
            return True
        c = hexagon.corners
        if any(segments_meet(p, q, c[i], c[(i + 1) % 6]) for i in range(6)):
            return True
    return False


def behind_hexagons(svg: str) -> list[tuple[str, str, str, str]]:
    """(source, target, aspect, hexagon) for every coupling path that passes through a hexagon it does
    not connect."""
    hexes = hexagons(svg)
    bad = []
    for c in couplings(svg):
        for uid, h in hexes.items():
            if uid not in (c.source, c.target) and crosses(c.points, h):
                bad.append((c.source, c.target, c.aspect, uid))
    return bad


def arrow_tip_offset(svg: str) -> float:
    """How far the arrowhead's tip lies from its path's end, along the path (0: the tip is the end)."""
    ref_x, _, d = MARKER_RE.search(svg).groups()
    tip_x = max(float(v) for v in NUM_RE.findall(d)[0::2])
    return abs(float(ref_x) - tip_x)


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


def expected_paths(graph: dict[str, Any]) -> list[tuple[str, str, str]]:
    """(source, target, aspect letter) of every path the drawing should hold: one per aspect an edge enters."""
    return sorted((e["source"], e["target"], ASPECT_LETTER[a])
                  for e in graph["edges"] for a in (e["aspects"] or ["input"]))


def check_drawing(client: Any, system_id: str, headers: dict[str, str] | None = None) -> str:
    """The drawing of a stored system's page, checked against its network: one hexagon per unit and
    one path per aspect each coupling enters, from the source's O corner to the target's aspect
    circle (the arrowhead's tip on it, within 1 px), no overlaps."""
    r = client.get(f"/ui/systems/{system_id}", headers=headers or {})
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    svg = r.text[r.text.index("<svg"):r.text.index("</svg>") + 6]
    graph = client.get(f"/v1/systems/{system_id}/graph", headers=headers or {}).json()
    hexes = hexagons(svg)
    assert sorted(hexes) == sorted(n["id"] for n in graph["nodes"])
    assert svg.count("data-unit-id=") == len(graph["nodes"])
    drawn = couplings(svg)
    assert sorted((c.source, c.target, c.aspect) for c in drawn) == expected_paths(graph)
    assert arrow_tip_offset(svg) == 0.0
    for c in drawn:  # from the source's O corner to the target's aspect circle
        assert c.first == pytest.approx(hexes[c.source].corners[CORNER_INDEX["O"]], abs=0.11)
        assert math.dist(c.last, hexes[c.target].corners[CORNER_INDEX[c.aspect]]) == pytest.approx(CORNER_R, abs=1.0)
    assert overlapping(hexes, gap=10.0) == []
    return svg
