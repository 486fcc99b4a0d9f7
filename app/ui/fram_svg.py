"""The FRAM drawing of a stored system as server-side SVG: the markup of what
:mod:`app.ui.fram_geometry` places.

Hexagons are filled by their coupling loss degree ``CL_i`` (SPEC §2.3) on a sequential scale
shown in the legend; each coupling carries its labels on its line.

A drawing of one revision of a system can mark what changed (docs/ui.md, "Revisions"): a unit
or coupling carries ``data-change`` (``added``, ``edited`` and ``removed-next``, space-separated
when several apply), its accessible name and tooltip say it in words, a marked unit shows a
text tag inside its hexagon and a marked coupling a halo (added, edited) or dashes (removed by
the next revision), so no mark is told by its colour alone (ui.css colours them).
"""

from __future__ import annotations

import math
from html import escape
from typing import Any

import networkx as nx

from app.ui.fram_geometry import (
    ARROW_TIP,
    CORNER_R,
    LETTER,
    MARGIN,
    Drawn,
    Point,
    corner,
    drawing_geometry,
    hexagon_points,
    midway,
    trace,
)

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


def _f(v: float) -> str:
    return f"{v:.1f}"


#: where a unit's bound assets are shown on the page (filled per request: :func:`app.ui.pages.bound_assets.with_assets`)
ASSETS_SLOT = 'data-unit-assets="{uid}"'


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
    geometry = drawing_geometry(g, graph, definition)
    centres, lay, from_file, drawn = geometry.centres, geometry.layout, geometry.from_file, geometry.drawn
    width, height = geometry.width, geometry.height
    max_cl = max((float(u["coupling_loss"]) for u in coupling["units"]), default=0.0)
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


def label_text(labels: list[str], limit: int = 30) -> str:
    """A coupling's labels as drawn on its line (shortened past ``limit`` characters)."""
    text = ", ".join(labels) or "added by hand"
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _label(d: Drawn) -> str:
    """The coupling's labels on its line, halfway along it (hidden by the page at a zoom too small to
    read them)."""
    (x, y), _ = midway(trace(d.pts, d.square))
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
