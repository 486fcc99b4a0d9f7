"""Where the FRAM drawing of a stored system puts things: hexagons, aspect corners and couplings.

Each unit is a flat-topped hexagon with its six aspect corners where the FRAM Model
Visualiser puts them: Time top left, Control top right, Input left, Output right,
Precondition bottom left, Resource bottom right. Each coupling is drawn from the O corner
of its source to every aspect it enters at its target (one path per aspect; a coupling added
by hand enters at I), its arrowhead's tip on the aspect's circle. Where the units were
imported from the FRAM Model Visualiser with their drawing positions (unit metadata ``fram:x``
and ``fram:y``), the hexagons keep them, scaled; otherwise the layered layout
(:mod:`app.ui.layered_drawing`) places them. A coupling whose curve would pass behind a
hexagon it does not connect (and, with the file's positions, every coupling) is routed around
the hexagons instead (:mod:`app.ui.routing`). :mod:`app.ui.fram_svg` writes the markup.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import networkx as nx

from app.fram.labels import normalise_label
from app.ui.layered_drawing import Layout, layered_layout
from app.ui.routing import Router

R = 58.0  # circumradius of a hexagon
H = math.sqrt(3) * R  # its height (flat top and bottom)
DX = 2 * R + 118.0
DY = H + 40.0
MARGIN = 56.0
LEGEND_H = 74.0
CORNER_R = 9.0
#: the x of the arrowhead's tip in its marker: the marker's reference point, so the tip is the path's end
ARROW_TIP = 10.0
LANE_LABEL = 26.0  # room above a subsystem lane for its name

#: corner angle (degrees, counter-clockwise from the right) of each aspect
CORNERS: dict[str, float] = {"output": 0, "control": 60, "time": 120, "input": 180,
                             "precondition": 240, "resource": 300}
LETTER = {"time": "T", "control": "C", "input": "I", "output": "O", "precondition": "P", "resource": "R"}
RECEIVING_ORDER = ("input", "precondition", "resource", "control", "time")


def corner(cx: float, cy: float, aspect: str, r: float = R) -> tuple[float, float]:
    """Where ``aspect``'s corner is on the hexagon centred at (cx, cy) (at radius ``r``)."""
    a = math.radians(CORNERS[aspect])
    return cx + r * math.cos(a), cy - r * math.sin(a)


def outward(aspect: str) -> tuple[float, float]:
    """The unit vector out of the hexagon at ``aspect``'s corner: how a coupling comes in there."""
    a = math.radians(CORNERS[aspect])
    return math.cos(a), -math.sin(a)


def hexagon_points(cx: float, cy: float, r: float = R) -> list[tuple[float, float]]:
    """The six corners of the flat-topped hexagon centred at (cx, cy)."""
    return [(cx + r * math.cos(math.radians(60 * k)), cy - r * math.sin(math.radians(60 * k))) for k in range(6)]


def receiving_aspect(aspects: list[str]) -> str:
    """The first of :data:`RECEIVING_ORDER` among ``aspects`` (``input`` when none): the aspect the
    layout lets a coupling enter by."""
    for a in RECEIVING_ORDER:
        if a in aspects:
            return a
    return "input"


#: the room (px) two hexagons placed from a file's positions keep between their centres, across
#: (``FMV_PITCH_X``) or along (``FMV_PITCH_Y``) the page: a hexagon, its aspect circles and a lane
#: for couplings
FMV_PITCH_X = 2 * R + 2 * CORNER_R + 40.0
FMV_PITCH_Y = H + 2 * CORNER_R + 40.0
#: a file's positions are scaled at most this much to pull its hexagons apart; past it (units
#: stacked on one another) the layered layout is used
FMV_MAX_SCALE = 6.0


Point = tuple[float, float]


def file_positions(definition: dict[str, Any], ids: list[str]) -> dict[str, Point] | None:
    """Each unit's drawing position from its metadata (``fram:x``, ``fram:y``, stored by the ``.xfmv``
    import), or None unless every unit of ``ids`` has one (finite numbers)."""
    meta = {u.get("id"): u.get("metadata") or {} for u in definition.get("units", [])}
    out: dict[str, Point] = {}
    for uid in ids:
        m = meta.get(uid) or {}
        try:
            x, y = float(m["fram:x"]), float(m["fram:y"])
        except (KeyError, TypeError, ValueError):
            return None
        if not (math.isfinite(x) and math.isfinite(y)):
            return None
        out[uid] = (x, y)
    return out or None


def fmv_scale(pos: dict[str, Point]) -> float | None:
    """The least factor (at least 1) by which the positions are multiplied so that every two hexagons
    are :data:`FMV_PITCH_X` apart across or :data:`FMV_PITCH_Y` along; None past :data:`FMV_MAX_SCALE`.

    A uniform scale keeps the file's picture: every centre's relative position, and so the order of the
    centres across and down the page, is the file's."""
    pts = sorted(pos.values())
    scale = 1.0
    for i, (ax, ay) in enumerate(pts):  # sorted by x: only the pairs closer than the pitch across matter
        for bx, by in pts[i + 1:]:
            dx, dy = bx - ax, abs(by - ay)
            if dx >= FMV_PITCH_X:  # apart across at any scale from 1 up
                break
            need = min(FMV_PITCH_X / dx if dx > 0 else math.inf, FMV_PITCH_Y / dy if dy > 0 else math.inf)
            if need > FMV_MAX_SCALE:
                return None
            scale = max(scale, need)
    return scale


def fram_layout(g: nx.DiGraph, definition: dict[str, Any] | None = None
                ) -> tuple[dict[str, Point], Layout, bool]:
    """Centre of every unit's hexagon in SVG coordinates (legend above, margins around), the layout,
    and whether the centres are the file's positions (scaled) rather than the layered layout's."""
    ids = list(g.nodes)
    pos = file_positions(definition or {}, ids) if ids else None
    scale = fmv_scale(pos) if pos else None
    if pos and scale is not None:
        x0 = min(x for x, _ in pos.values())
        y0 = min(y for _, y in pos.values())
        ox, oy = MARGIN + R + 2 * CORNER_R, MARGIN + LEGEND_H + H / 2 + 2 * CORNER_R
        centres = {n: (ox + (x - x0) * scale, oy + (y - y0) * scale) for n, (x, y) in pos.items()}
        return centres, Layout(nodes={}), True
    lanes = {n: d.get("subsystem") for n, d in g.nodes(data=True)}
    tops = {(e[0], e[1]) for e in g.edges
            if receiving_aspect(list(g.edges[e].get("aspects") or [])) in ("time", "control")}
    lay = layered_layout(g, dx=DX, dy=DY, lanes=lanes, lane_gap=LANE_LABEL, node_height=H, top_channel=tops)
    ox, oy = MARGIN + R, MARGIN + LEGEND_H + H / 2
    centres = {n: (ox + p.x, oy + p.y) for n, p in lay.nodes.items()}
    lay.waypoints = {e: [(ox + x, oy + y) for x, y in pts] for e, pts in lay.waypoints.items()}
    lay.lanes = [(name, oy + top, oy + bottom) for name, top, bottom in lay.lanes]
    lay.channels = {e: oy + v for e, v in lay.channels.items()}
    _gap_channels(g, centres, lay)
    return centres, lay, False


def entered(e: dict[str, Any]) -> list[str]:
    """The aspects a coupling enters, in :data:`RECEIVING_ORDER` (``input`` for one added by hand)."""
    aspects = set(e.get("aspects") or [])
    return [a for a in RECEIVING_ORDER if a in aspects] or ["input"]


def aspect_labels(e: dict[str, Any], aspect: str, target: dict[str, Any] | None) -> list[str]:
    """The coupling's labels that enter ``aspect`` of its target (all of them when the target's
    definition does not say: a coupling added by hand)."""
    labels = list(e.get("labels") or [])
    if target is None:
        return labels
    theirs = {normalise_label(v) for v in target.get(aspect) or [] if isinstance(v, str)}
    mine = [v for v in labels if normalise_label(v) in theirs]
    return mine or labels


@dataclass
class Drawn:
    """One path of a coupling: into one aspect of its target."""

    edge: dict[str, Any]
    aspect: str
    pts: list[Point]
    #: a polyline (drawn with rounded corners) rather than a chain of cubic curves
    square: bool
    labels: list[str]


def _on_circle(pts: list[Point], corner_at: Point) -> list[Point]:
    """The path with its last point moved from the corner's centre to the corner's circle, where the
    path comes in (the direction from its last control point), so the arrowhead's tip touches it."""
    cx, cy = corner_at
    px, py = pts[-2]
    d = math.hypot(px - cx, py - cy)
    if d < 1e-6:
        return pts
    return [*pts[:-1], (cx + (px - cx) / d * CORNER_R, cy + (py - cy) / d * CORNER_R)]


def _coupling_paths(g: nx.DiGraph, graph: dict[str, Any], definition: dict[str, Any], centres: dict[str, Point],
                    lay: Layout, from_file: bool) -> list[Drawn]:
    """Every path of every coupling: the layered layout's curve where it passes behind no hexagon it
    does not connect, else (and always with the file's positions) one routed around the hexagons."""
    targets = {u.get("id"): u for u in definition.get("units", [])}
    router = Router(centres, r_block=R + CORNER_R + 6, r_hit=R + 1.5)
    out: list[Drawn] = []
    later: list[Drawn] = []
    for e in graph["edges"]:
        s, t = e["source"], e["target"]
        for aspect in entered(e):
            labels = aspect_labels(e, aspect, targets.get(t))
            if s == t:  # a unit feeding itself: a loop out of O and back into the aspect, beside the hexagon
                d = Drawn(e, aspect, _self_loop(centres[s], aspect), True, labels)
            elif from_file:
                d = Drawn(e, aspect, [], True, labels)
                later.append(d)
            else:
                square = (s, t) in lay.channels
                d = Drawn(e, aspect, _layered_route(centres, lay, e, aspect), square, labels)
                if router.crosses(trace(d.pts, square), (s,)):  # behind its own target too: round it
                    later.append(d)
            out.append(d)
    # the longest first: they cross the most hexagons, and have the fewest ways round
    later.sort(key=lambda d: -math.dist(centres[d.edge["source"]], centres[d.edge["target"]]))
    for d in later:
        s, t = d.edge["source"], d.edge["target"]
        found = router.route(corner(*centres[s], "output"), (1.0, 0.0), corner(*centres[t], d.aspect),
                             outward(d.aspect))
        if found is not None:
            d.pts, d.square = found, True
        elif not d.pts:
            d.pts, d.square = _layered_route(centres, lay, d.edge, d.aspect), False
    for d in out:
        d.pts = _on_circle(d.pts, corner(*centres[d.edge["target"]], d.aspect))
    return out


def _self_loop(c: Point, aspect: str) -> list[Point]:
    start, end = corner(*c, "output"), corner(*c, aspect)
    ox, oy = outward(aspect)
    below = c[1] + H / 2 + 30
    far = (end[0] + ox * 24, end[1] + oy * 24)
    return [start, (start[0] + 24, start[1]), (start[0] + 24, below), (min(far[0], c[0] - R - 24), below),
            (min(far[0], c[0] - R - 24), far[1]), far, end]


def _gap_channels(g: nx.DiGraph, centres: dict[str, tuple[float, float]], lay: Layout) -> None:
    """A backward edge from one lane to another runs back just above its target's lane
    (into I, T or C) or just below it (into P or R): its vertical legs stand in the gaps
    between columns, so it crosses no hexagon on the way."""
    if not lay.lanes:
        return
    used: dict[tuple[int, bool], int] = {}

    def lane_at(y: float) -> int | None:
        return next((i for i, (_, t, b) in enumerate(lay.lanes) if t <= y <= b), None)

    for u, v, d in g.edges(data=True):
        if (u, v) not in lay.backward or (u, v) in lay.channels or lay.waypoints.get((u, v)):
            continue
        lu, lv = lane_at(centres[u][1]), lane_at(centres[v][1])
        if lu is None or lv is None or lu == lv:
            continue
        below = receiving_aspect(list(d.get("aspects") or [])) in ("precondition", "resource")
        k = used.get((lv, below), 0)
        used[(lv, below)] = k + 1
        _, top, bottom = lay.lanes[lv]
        lay.channels[(u, v)] = bottom + 8 + 7 * k if below else top + 6 + 7 * k


def _layered_route(centres: dict[str, tuple[float, float]], lay: Layout, e: dict[str, Any],
                   aspect: str) -> list[tuple[float, float]]:
    """The control polygon of a coupling into ``aspect``: start, then (c1, c2, end) per cubic segment
    (for a coupling in a channel, the corners of its polyline).

    It leaves the source's O corner heading right, passes every waypoint horizontally
    (heading left on a coupling that runs back), and enters the receiving corner along
    the corner's outward direction.
    """
    s, t = e["source"], e["target"]
    start = corner(*centres[s], "output")
    end = corner(*centres[t], aspect)
    ox, oy = outward(aspect)
    back = (s, t) in lay.backward
    way = lay.waypoints.get((s, t), [])
    if (s, t) in lay.channels:  # back along a channel, square turns
        ych, d = lay.channels[(s, t)], 20.0
        pts = [start, (start[0] + d, start[1]), (start[0] + d, ych)]
        if aspect == "input":
            pts += [(end[0] - d, ych), (end[0] - d, end[1]), end]
        else:
            pts += [(end[0], ych), end]
        return pts
    pts = [start]
    px, py, pdx = start[0], start[1], 1.0
    for i, (wx, wy) in enumerate(way):
        wdx = -1.0 if back else 1.0
        if back and i == 0:  # turn round beside the source
            c1, c2 = (px + 44, py), (px + 44, wy)
        else:
            h = max(30.0, abs(wx - px) / 2)
            c1, c2 = (px + pdx * h, py), (wx - wdx * h, wy)
        pts += [c1, c2, (wx, wy)]
        px, py, pdx = wx, wy, wdx
    span = math.hypot(end[0] - px, end[1] - py)
    k = min(max(40.0, 0.4 * span), 64.0) if not way else 44.0
    if back and way:
        c1 = (px - (R + 44), py)
        k = 44.0
    elif back:  # adjacent columns, no room for waypoints: a wide loop
        k = max(k, 110.0)
        c1 = (px + k, py)
    else:
        h = min(max(30.0, abs(end[0] - px) / 2), 90.0)
        c1 = (px + pdx * h, py)
    pts += [c1, (end[0] + ox * k, end[1] + oy * k), end]
    return pts


def trace(pts: list[tuple[float, float]], square: bool) -> list[tuple[float, float]]:
    """Points on a drawn coupling (its polyline, or its cubic segments sampled), for the extent."""
    if square:
        return pts
    out = [pts[0]]
    for i in range(1, len(pts), 3):
        p0, p1, p2, p3 = pts[i - 1], pts[i], pts[i + 1], pts[i + 2]
        for k in range(1, 13):
            t = k / 12
            a, b, c, d = (1 - t) ** 3, 3 * (1 - t) ** 2 * t, 3 * (1 - t) * t * t, t ** 3
            out.append((a * p0[0] + b * p1[0] + c * p2[0] + d * p3[0], a * p0[1] + b * p1[1] + c * p2[1] + d * p3[1]))
    return out


def midway(pts: list[Point]) -> tuple[Point, Point]:
    """The point halfway along a polyline, and the direction of the polyline there."""
    lengths = [math.dist(a, b) for a, b in zip(pts, pts[1:], strict=False)]
    half = sum(lengths) / 2
    for (a, b), n in zip(zip(pts, pts[1:], strict=False), lengths, strict=True):
        if n > 0 and half <= n:
            f = half / n
            return (a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f), ((b[0] - a[0]) / n, (b[1] - a[1]) / n)
        half -= n
    return pts[-1], (1.0, 0.0)


@dataclass
class Geometry:
    """Where a whole drawing puts things: each hexagon's centre, the layout (lanes, channels, waypoints),
    whether the centres are the file's positions, every path of every coupling, and the drawing's size."""

    centres: dict[str, Point]
    layout: Layout
    from_file: bool
    drawn: list[Drawn]
    width: float
    height: float


def drawing_geometry(g: nx.DiGraph, graph: dict[str, Any], definition: dict[str, Any]) -> Geometry:
    """The drawing's geometry: the hexagons placed (:func:`fram_layout`) and moved up to close any gap
    under the legend, the couplings' paths (:func:`_coupling_paths`), and a size that holds them all
    (600 px wide at least)."""
    centres, lay, from_file = fram_layout(g, definition)
    top = min([c[1] - H / 2 for c in centres.values()]
              + [y for (s_, t_) in g.edges for _, y in trace(_layered_route(centres, lay, g.edges[s_, t_],
                                                                            entered(g.edges[s_, t_])[0]),
                                                             (s_, t_) in lay.channels)
                 if not from_file and s_ != t_]
              + [t for _, t, _ in lay.lanes], default=0.0)
    shift = top - (MARGIN + LEGEND_H - 20)
    if shift > 0 and not from_file:  # nothing above the first row: close the gap under the legend
        centres = {n: (x, y - shift) for n, (x, y) in centres.items()}
        lay.waypoints = {e: [(x, y - shift) for x, y in pts] for e, pts in lay.waypoints.items()}
        lay.lanes = [(name, t - shift, b - shift) for name, t, b in lay.lanes]
        lay.channels = {e: v - shift for e, v in lay.channels.items()}
    drawn = _coupling_paths(g, graph, definition, centres, lay, from_file)
    traced = [p for d in drawn for p in trace(d.pts, d.square)]
    xs = [c[0] + R + CORNER_R for c in centres.values()] + [x for x, _ in traced]
    ys = [c[1] + H / 2 + CORNER_R for c in centres.values()] + [y for _, y in traced]
    width = max(max(xs, default=0.0) + MARGIN, 600.0)
    height = max(ys + [b for _, _, b in lay.lanes], default=0.0) + MARGIN
    return Geometry(centres, lay, from_file, drawn, width, height)
