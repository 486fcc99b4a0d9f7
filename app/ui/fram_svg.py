"""The FRAM drawing of a stored system as server-side SVG.

Each unit is a flat-topped hexagon with its six aspect corners where the FRAM Model
Visualiser puts them: Time top left, Control top right, Input left, Output right,
Precondition bottom left, Resource bottom right. Each coupling is drawn from the O corner
of its source to every aspect it enters at its target (one path per aspect; a coupling added
by hand enters at I), its arrowhead's tip on the aspect's circle and its labels on the line.
Where the units were imported from the FRAM Model Visualiser with their drawing positions
(unit metadata ``fram:x`` and ``fram:y``), the hexagons keep them, scaled; otherwise the
layered layout (:mod:`app.ui.layered_drawing`) places them. A coupling whose curve would pass behind a
hexagon it does not connect (and, with the file's positions, every coupling) is routed around
the hexagons instead (:mod:`app.ui.routing`). Hexagons are filled by their coupling loss
degree ``CL_i`` (SPEC §2.3) on a sequential scale shown in the legend.

A drawing of one revision of a system can mark what changed (docs/ui.md, "Revisions"): a unit
or coupling carries ``data-change`` (``added``, ``edited`` and ``removed-next``, space-separated
when several apply), its accessible name and tooltip say it in words, a marked unit shows a
text tag inside its hexagon and a marked coupling a halo (added, edited) or dashes (removed by
the next revision), so no mark is told by its colour alone (ui.css colours them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from html import escape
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

#: what each change mark of a drawing shows inside a hexagon: (symbol, word)
CHANGE_TAGS: dict[str, tuple[str, str]] = {"added": ("+", "added"), "edited": ("~", "edited"),
                                           "removed-next": ("−", "removed")}

#: a sequential palette (light to dark) for the coupling loss degree
PALETTE = ["#fff7d6", "#fde29a", "#fdb462", "#f47c45", "#d7301f", "#99000d"]


def colour(t: float) -> str:
    """Colour of a normalised coupling loss ``t ∈ [0, 1]``, interpolated on :data:`PALETTE`."""
    t = min(max(t, 0.0), 1.0) * (len(PALETTE) - 1)
    i = min(int(t), len(PALETTE) - 2)
    f = t - i
    a = [int(PALETTE[i][k:k + 2], 16) for k in (1, 3, 5)]
    b = [int(PALETTE[i + 1][k:k + 2], 16) for k in (1, 3, 5)]
    return "#" + "".join(f"{round(x + (y - x) * f):02x}" for x, y in zip(a, b, strict=True))


def text_colour(t: float) -> str:
    return "#ffffff" if t > 0.62 else "#1d232a"


def corner(cx: float, cy: float, aspect: str, r: float = R) -> tuple[float, float]:
    a = math.radians(CORNERS[aspect])
    return cx + r * math.cos(a), cy - r * math.sin(a)


def outward(aspect: str) -> tuple[float, float]:
    a = math.radians(CORNERS[aspect])
    return math.cos(a), -math.sin(a)


def hexagon_points(cx: float, cy: float, r: float = R) -> list[tuple[float, float]]:
    return [(cx + r * math.cos(math.radians(60 * k)), cy - r * math.sin(math.radians(60 * k))) for k in range(6)]


def wrap(text: str, width: int = 16, lines: int = 4) -> list[str]:
    words = text.split()
    out: list[str] = []
    line = ""
    for w in words:
        if len(w) > width:
            w = w[: width - 1] + "…"
        if not line:
            line = w
        elif len(line) + 1 + len(w) <= width:
            line += " " + w
        else:
            out.append(line)
            line = w
    if line:
        out.append(line)
    if len(out) > lines:
        out = out[:lines]
        out[-1] = (out[-1][: width - 1] + "…") if len(out[-1]) >= width else out[-1] + "…"
    return out


def receiving_aspect(aspects: list[str]) -> str:
    for a in RECEIVING_ORDER:
        if a in aspects:
            return a
    return "input"


def _f(v: float) -> str:
    return f"{v:.1f}"


#: the room (px) two hexagons placed from a file's positions keep between their centres, across
#: (``FMV_PITCH_X``) or along (``FMV_PITCH_Y``) the page: a hexagon, its aspect circles and a lane
#: for couplings
FMV_PITCH_X = 2 * R + 2 * CORNER_R + 40.0
FMV_PITCH_Y = H + 2 * CORNER_R + 40.0
#: a file's positions are scaled at most this much to pull its hexagons apart; past it (units
#: stacked on one another) the layered layout is used
FMV_MAX_SCALE = 6.0
#: where a unit's bound assets are shown on the page (filled per request: :func:`app.ui.pages.bound_assets.with_assets`)
ASSETS_SLOT = 'data-unit-assets="{uid}"'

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


def _routes(g: nx.DiGraph, graph: dict[str, Any], definition: dict[str, Any], centres: dict[str, Point],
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
                d = Drawn(e, aspect, _route(centres, lay, e, aspect), square, labels)
                if router.crosses(_trace(d.pts, square), (s,)):  # behind its own target too: round it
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
            d.pts, d.square = _route(centres, lay, d.edge, d.aspect), False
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


def fram_svg(definition: dict[str, Any], coupling: dict[str, Any], graph: dict[str, Any], *,
             unit_marks: dict[str, list[str]] | None = None,
             coupling_marks: dict[tuple[str, str], list[str]] | None = None,
             mark_notes: dict[str, str] | None = None) -> str:
    """The whole drawing as an ``<svg>`` element (a string), with a title, description and legend.

    ``unit_marks`` and ``coupling_marks`` give the change marks (keys of :data:`CHANGE_TAGS`) of
    units and couplings, ``mark_notes`` each mark in words ("added in revision 2"). Each hexagon has
    an empty slot for its bound assets (:data:`ASSETS_SLOT`), filled per request."""
    unit_marks, coupling_marks, notes = unit_marks or {}, coupling_marks or {}, mark_notes or {}
    g = nx.DiGraph()
    for node in graph["nodes"]:
        g.add_node(node["id"], **node)
    for e in graph["edges"]:
        g.add_edge(e["source"], e["target"], **e)
    units = {u["id"]: u for u in coupling["units"]}
    centres, lay, from_file = fram_layout(g, definition)
    top = min([c[1] - H / 2 for c in centres.values()]
              + [y for (s_, t_) in g.edges for _, y in _trace(_route(centres, lay, g.edges[s_, t_],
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
    drawn = _routes(g, graph, definition, centres, lay, from_file)
    max_cl = max((float(u["coupling_loss"]) for u in coupling["units"]), default=0.0)
    traced = [p for d in drawn for p in _trace(d.pts, d.square)]
    xs = [c[0] + R + CORNER_R for c in centres.values()] + [x for x, _ in traced]
    ys = [c[1] + H / 2 + CORNER_R for c in centres.values()] + [y for _, y in traced]
    width = max(max(xs, default=0.0) + MARGIN, 600.0)
    height = max(ys + [b for _, _, b in lay.lanes], default=0.0) + MARGIN
    name = definition.get("name") or "system"
    n_paths = len(drawn)
    parts = [
        # a group, not an image: an image's parts are hidden from screen readers, and the hexagons are buttons
        f'<svg xmlns="http://www.w3.org/2000/svg" class="fram" role="group" aria-labelledby="fram-title" '
        'aria-describedby="fram-desc" '
        f'viewBox="0 0 {_f(width)} {_f(height)}" width="{_f(width)}" height="{_f(height)}" '
        f'data-units="{g.number_of_nodes()}" data-couplings="{g.number_of_edges()}" '
        f'data-layout="{"file" if from_file else "layered"}">',
        f'<title id="fram-title">FRAM network of {escape(name)}</title>',
        f'<desc id="fram-desc">{g.number_of_nodes()} units drawn as hexagons and {g.number_of_edges()} '
        'couplings, each from the output (O) corner of a unit to every aspect corner it enters at the '
        f'unit it feeds ({n_paths} lines), labelled with what it carries; hexagons are coloured by '
        'coupling loss degree'
        + (', placed where the FRAM Model Visualiser file put them' if from_file else '')
        + '. The table below lists the same indices.'
        + (' Units and couplings that changed carry a change mark; the legend above the drawing and the '
           'tables under it list them.' if unit_marks or coupling_marks else '') + '</desc>',
        # the arrow's tip (x = 10) is the path's end, which lies on the aspect's circle
        f'<defs><marker id="arrow" viewBox="0 0 10 8" refX="{ARROW_TIP:g}" refY="4" markerWidth="10" '
        'markerHeight="8" markerUnits="userSpaceOnUse" orient="auto"><path d="M0,0 L10,4 L0,8 z" fill="#45505b"/>'
        '</marker><linearGradient id="cl-scale" x1="0" x2="1" y1="0" y2="0">'
        + "".join(f'<stop offset="{k / (len(PALETTE) - 1):.3f}" stop-color="{c}"/>' for k, c in enumerate(PALETTE))
        + "</linearGradient></defs>",
        _legend(max_cl),
        "".join(
            f'<g class="lane"><rect x="{_f(MARGIN / 3)}" y="{_f(t)}" width="{_f(width - 2 * MARGIN / 3)}" '
            f'height="{_f(b - t)}" rx="8"/><text x="{_f(MARGIN / 3 + 10)}" y="{_f(t + 17)}">'
            f'subsystem: {escape(name)}</text></g>'
            for name, t, b in lay.lanes),
        # the couplings are in each unit's details and the tables; read out here they would drown the buttons
        '<g class="couplings" aria-hidden="true">',
    ]
    for d in drawn:
        s, t = d.edge["source"], d.edge["target"]
        parts.append(_edge(d, marks=coupling_marks.get((s, t), []), notes=notes))
    parts.append('</g><g class="coupling-labels" aria-hidden="true">')
    parts.extend(_label(d) for d in drawn)
    parts.append('</g><g class="units" role="group" aria-label="units">')
    for n in g.nodes:
        u = units.get(n, {})
        cl = float(u.get("coupling_loss", 0.0))
        parts.append(_hexagon(n, g.nodes[n], centres[n], cl, cl / max_cl if max_cl > 0 else 0.0, u,
                              marks=unit_marks.get(n, []), notes=notes))
    parts.append('</g><g class="bound-assets" role="group" aria-label="bound assets">')
    for n in g.nodes:
        cx, cy = centres[n]
        parts.append(f'<g class="unit-assets" {ASSETS_SLOT.format(uid=escape(n))} '
                     f'transform="translate({_f(cx)},{_f(cy)})"></g>')
    parts.append("</g></svg>")
    return "".join(parts)


def _legend(max_cl: float) -> str:
    x0, y0, w = MARGIN, 18.0, 220.0
    ticks = "".join(
        f'<line x1="{_f(x0 + w * k / 4)}" y1="{_f(y0 + 26)}" x2="{_f(x0 + w * k / 4)}" y2="{_f(y0 + 30)}" '
        f'stroke="#45505b"/>'
        f'<text x="{_f(x0 + w * k / 4)}" y="{_f(y0 + 42)}" text-anchor="middle" class="tick">'
        f'{max_cl * k / 4:.3g}</text>'
        for k in range(5))
    lx = x0 + w + 48
    hx, hy = lx + 12, y0 + 20
    sample = " ".join(f"{_f(px)},{_f(py)}" for px, py in hexagon_points(hx, hy, 12))
    return (
        '<g class="legend" aria-hidden="true">'
        f'<text x="{_f(x0)}" y="{_f(y0 + 6)}" class="legend-title">coupling loss degree '
        'CL<tspan baseline-shift="sub" font-size="9">i</tspan> (dimensionless)</text>'
        f'<rect x="{_f(x0)}" y="{_f(y0 + 12)}" width="{_f(w)}" height="14" fill="url(#cl-scale)" '
        'stroke="#45505b" stroke-width="0.6"/>'
        f"{ticks}"
        f'<polygon points="{sample}" fill="#fde29a" stroke="#45505b"/>'
        f'<text x="{_f(lx + 30)}" y="{_f(y0 + 10)}" class="tick">unit: T time, C control, I input,</text>'
        f'<text x="{_f(lx + 30)}" y="{_f(y0 + 23)}" class="tick">O output, P precondition, R resource</text>'
        f'<path d="M{_f(lx)},{_f(y0 + 40)} L{_f(lx + 24)},{_f(y0 + 40)}" stroke="#45505b" stroke-width="1.6" '
        'marker-end="url(#arrow)" fill="none"/>'
        f'<text x="{_f(lx + 30)}" y="{_f(y0 + 44)}" class="tick">coupling O → receiving aspect; width ∝ weight z</text>'
        "</g>"
    )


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


def _route(centres: dict[str, tuple[float, float]], lay: Layout, e: dict[str, Any],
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


def _trace(pts: list[tuple[float, float]], square: bool) -> list[tuple[float, float]]:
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


def _rounded(pts: list[tuple[float, float]], r: float = 9.0) -> str:
    """A polyline with its corners rounded (quadratic curves of radius about ``r``)."""
    out = [f"M{_f(pts[0][0])},{_f(pts[0][1])}"]
    for i in range(1, len(pts) - 1):
        (ax, ay), (bx, by), (cx, cy) = pts[i - 1], pts[i], pts[i + 1]
        l1, l2 = math.hypot(bx - ax, by - ay), math.hypot(cx - bx, cy - by)
        if l1 < 1e-6 or l2 < 1e-6:
            continue
        k1, k2 = min(r, l1 / 2) / l1, min(r, l2 / 2) / l2
        out.append(f" L{_f(bx - (bx - ax) * k1)},{_f(by - (by - ay) * k1)}"
                   f" Q{_f(bx)},{_f(by)} {_f(bx + (cx - bx) * k2)},{_f(by + (cy - by) * k2)}")
    out.append(f" L{_f(pts[-1][0])},{_f(pts[-1][1])}")
    return "".join(out)


def _said(marks: list[str], notes: dict[str, str]) -> str:
    """The marks in words, for an accessible name or a tooltip: "; added in revision 2"."""
    return "".join(f"; {notes.get(m, m)}" for m in marks)


def _path_d(pts: list[Point], square: bool) -> str:
    return _rounded(pts) if square else f"M{_f(pts[0][0])},{_f(pts[0][1])}" + "".join(
        f" C{_f(pts[i][0])},{_f(pts[i][1])} {_f(pts[i + 1][0])},{_f(pts[i + 1][1])}"
        f" {_f(pts[i + 2][0])},{_f(pts[i + 2][1])}"
        for i in range(1, len(pts), 3))


def _edge(d: Drawn, marks: list[str] | None = None, notes: dict[str, str] | None = None) -> str:
    marks = marks or []
    e = d.edge
    path = _path_d(d.pts, d.square)
    weight = float(e.get("weight", 1.0))
    labels = ", ".join(d.labels) or "added by hand"
    aspects = ", ".join(e.get("aspects") or []) or "input"
    title = (f"{e['source']} → {e['target']} ({d.aspect}; the coupling enters {aspects}): {labels}; "
             f"z = {weight:g}" + _said(marks, notes or {}))
    change = f' data-change="{" ".join(marks)}"' if marks else ""
    halo = (f'<path class="coupling-halo"{change} d="{path}" aria-hidden="true"/>'
            if any(m in ("added", "edited") for m in marks) else "")
    return (
        f'{halo}<path class="coupling" data-coupling="{escape(e["source"])}-&gt;{escape(e["target"])}" '
        f'data-aspect="{LETTER[d.aspect]}" d="{path}"{change} stroke-width="{0.8 + 1.2 * weight:.2f}" '
        f'marker-end="url(#arrow)"><title>{escape(title)}</title></path>'
    )


def _midway(pts: list[Point]) -> tuple[Point, Point]:
    """The point halfway along a polyline, and the direction of the polyline there."""
    lengths = [math.dist(a, b) for a, b in zip(pts, pts[1:], strict=False)]
    half = sum(lengths) / 2
    for (a, b), n in zip(zip(pts, pts[1:], strict=False), lengths, strict=True):
        if n > 0 and half <= n:
            f = half / n
            return (a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f), ((b[0] - a[0]) / n, (b[1] - a[1]) / n)
        half -= n
    return pts[-1], (1.0, 0.0)


def label_text(labels: list[str], limit: int = 30) -> str:
    """A coupling's labels as drawn on its line (shortened past ``limit`` characters)."""
    text = ", ".join(labels) or "added by hand"
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _label(d: Drawn) -> str:
    """The coupling's labels on its line, halfway along it (hidden by the page at a zoom too small to
    read them)."""
    (x, y), _ = _midway(_trace(d.pts, d.square))
    e = d.edge
    return (f'<text class="coupling-label" data-coupling="{escape(e["source"])}-&gt;{escape(e["target"])}" '
            f'data-aspect="{LETTER[d.aspect]}" x="{_f(x)}" y="{_f(y + 3.5)}">{escape(label_text(d.labels))}</text>')


def _change_tag(cx: float, cy: float, marks: list[str]) -> str:
    """The text tag of a marked unit, low in its hexagon (between its P and R corners): "+ added",
    or the symbols alone when several marks apply."""
    text = (" ".join(CHANGE_TAGS[m][0] for m in marks) if len(marks) > 1
            else f"{CHANGE_TAGS[marks[0]][0]} {CHANGE_TAGS[marks[0]][1]}")
    w = 5.6 * len(text) + 10
    return (f'<g class="change-tag" data-change="{" ".join(marks)}" aria-hidden="true">'
            f'<rect x="{_f(cx - w / 2)}" y="{_f(cy + 32)}" width="{_f(w)}" height="13" rx="6.5"/>'
            f'<text x="{_f(cx)}" y="{_f(cy + 41.5)}">{escape(text)}</text></g>')


def _hexagon(uid: str, node: dict[str, Any], centre: tuple[float, float], cl: float, t: float,
             indices: dict[str, Any], marks: list[str] | None = None, notes: dict[str, str] | None = None) -> str:
    marks = [m for m in marks or [] if m in CHANGE_TAGS]
    cx, cy = centre
    pts = " ".join(f"{_f(x)},{_f(y)}" for x, y in hexagon_points(cx, cy))
    name = str(node.get("name") or uid)
    lines = wrap(name)
    ink = text_colour(t)
    said = _said(marks, notes or {})
    label = f"{uid} {name}; coupling loss {cl:.3g}{said}"
    change = f' data-change="{" ".join(marks)}"' if marks else ""
    parts = [
        f'<g class="unit" data-unit-id="{escape(uid)}" data-cl="{cl:.6g}"{change} id="unit-{escape(uid)}" '
        'tabindex="0" role="button" '
        f'aria-label="{escape(label)}" aria-controls="unit-details">',
        f"<title>{escape(uid)}: {escape(name)} — CL {cl:.3g}, "
        f"κ {float(indices.get('coupling_index', 0.0)):.3f}{escape(said)}</title>",
        f'<polygon class="hex" points="{pts}" fill="{colour(t)}"/>',
    ]
    top = cy - 6.5 * (len(lines) - 1)  # under the assets badge at the top
    parts.append(f'<text x="{_f(cx)}" y="{_f(top - 6)}" class="uid" fill="{ink}">{escape(uid)}</text>')
    for i, line in enumerate(lines):
        parts.append(f'<text x="{_f(cx)}" y="{_f(top + 10 + 13 * i)}" class="uname" fill="{ink}">{escape(line)}</text>')
    for aspect, letter in LETTER.items():
        px, py = corner(cx, cy, aspect)
        parts.append(
            f'<g class="corner" data-aspect="{letter}"><circle cx="{_f(px)}" cy="{_f(py)}" r="{CORNER_R:g}"/>'
            f'<text x="{_f(px)}" y="{_f(py + 3.5)}">{letter}</text></g>')
    if marks:
        parts.append(_change_tag(cx, cy, marks))
    parts.append("</g>")
    return "".join(parts)
