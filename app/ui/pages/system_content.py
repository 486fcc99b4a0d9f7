"""The system page's content (``/ui/systems/{id}``): the FRAM drawing or, past the drawing limits,
a summary; what changed in the revision shown; the index table and the unit details."""

from __future__ import annotations

from html import escape
from typing import Any

from app.fram.definition import STATES
from app.ui.fram_svg import fram_svg
from app.ui.pages.bound_assets import ASSETS_DATA_SLOT
from app.ui.pages.revisions import REVISIONS_SLOT, Shown, change_legend, change_marks, what_changed
from app.ui.pages.shell import json_script
from app.ui.pages.system_index import index_table, shown_units, unit_details


def _not_drawn(row_id: str, units: int, couplings: int, limits: tuple[int, int], revision: int | None = None) -> str:
    sid = escape(row_id)
    q, amp = (f"?revision={revision}", f"&amp;revision={revision}") if revision is not None else ("", "")
    return (
        '<div class="card" id="drawing-summary" data-drawn="false">'
        f"<p><strong>Not drawn:</strong> this system has {units:,} units and {couplings:,} couplings, "
        f"more than the dashboard draws ({limits[0]:,} units and {limits[1]:,} couplings at most). "
        f'Draw it in a graph tool from its <a href="/v1/systems/{sid}/graph?format=graphml{amp}">GraphML</a>, or '
        f'in the FRAM Model Visualiser from its <a href="/v1/systems/{sid}/export{q}">.xfmv export</a>; '
        "its indices follow.</p></div>"
    )


#: the drawing's zoom buttons (shown by system.js, which does the zooming and panning)
DRAWING_TOOLS = (
    '<div class="toolbar drawing-tools" id="drawing-tools" role="toolbar" aria-label="zoom the drawing" '
    'aria-controls="drawing" hidden>'
    '<button type="button" data-zoom="out" aria-label="Zoom out">−</button>'
    '<button type="button" data-zoom="in" aria-label="Zoom in">+</button>'
    '<button type="button" data-zoom="fit">Fit</button>'
    '<button type="button" data-zoom="actual">100 %</button>'
    '<span class="muted" id="zoom-level" aria-live="off"></span></div>')


def system_content(row_id: str, name: str, description: str | None, definition: dict[str, Any],
                   coupling: dict[str, Any], graph: dict[str, Any] | None,
                   drawing_limits: tuple[int, int] | None = None, n_couplings: int | None = None,
                   shown: Shown | None = None) -> str:
    """The system page's content: the FRAM drawing, the sortable index table and the unit details.

    With ``drawing_limits`` = (units, couplings), a larger system gets a summary instead of
    the drawing (docs/ui.md); the table shows at most
    :data:`~app.ui.pages.system_index.TABLE_MAX_ROWS` units either way.
    Without ``graph`` (a system too large to draw, whose network is not read; ``n_couplings``
    then gives its size) the details name no neighbours. ``shown`` says which revision this is:
    its changes are marked, and tabled under the drawing; the content holds
    :data:`REVISIONS_SLOT` where the picker goes (:func:`~app.ui.pages.revisions.with_picker`).
    """
    shown = shown or Shown(revision=1, current=1)
    n_units = len(coupling["units"])
    n_couplings = len(graph["edges"]) if graph is not None else int(n_couplings or 0)
    drawn = graph is not None and (
        drawing_limits is None or (n_units <= drawing_limits[0] and n_couplings <= drawing_limits[1]))
    names = ({n["id"]: n.get("name") or n["id"] for n in graph["nodes"]} if graph is not None
             else {u["id"]: u.get("name") or u["id"] for u in definition.get("units", [])})
    listed_units = shown_units(coupling)
    # a drawn unit can be clicked whether or not its row is shown
    details = unit_details(coupling["units"] if drawn else listed_units, definition, names, graph)
    unit_marks, coupling_marks, notes = change_marks(shown)
    used = {m for ms in unit_marks.values() for m in ms} | (
        {m for ms in coupling_marks.values() for m in ms} if drawn else set())
    ahp = coupling.get("ahp", {})
    dims = ahp.get("dimension_weights", {})
    cr = ahp.get("consistency_ratio", {})
    legend = change_legend(used, shown)
    if drawn and graph is not None:
        picture = (legend + DRAWING_TOOLS + '<div class="drawing" id="drawing">'
                   + fram_svg(definition, coupling, graph, unit_marks=unit_marks, coupling_marks=coupling_marks,
                              mark_notes=notes)
                   + '</div><p class="muted" id="drawing-help">Click a hexagon or a row for the unit\'s aspects, '
                   "variability and bound assets; a badge on a hexagon opens the page of its worst bound asset. "
                   "Zoom with the buttons, Ctrl and the mouse wheel or + and − on the drawing; drag it to move "
                   "around. Coupling labels show on the lines once the zoom makes them readable; hover a coupling "
                   "for its labels and weight. When units name their subsystem, a lane groups each "
                   "subsystem.</p>")
    else:
        picture = (_not_drawn(row_id, n_units, n_couplings, drawing_limits or (0, 0), shown.query) + legend
                   + '<p class="muted">Click a row for the unit\'s aspects and variability.</p>')
    if graph is None:
        picture += ('<p class="muted" id="neighbours-unlisted">With this many couplings the details do not name '
                    "the units each one is fed by and feeds; the GraphML has them.</p>")
    sid = escape(row_id)
    q = f"?revision={shown.query}" if shown.query is not None else ""
    return (
        f'<div id="system" data-system-id="{sid}" data-revision="{shown.revision}" '
        f'data-current-revision="{shown.current}">'
        f"<h1>{escape(name)}</h1>"
        + (f'<p class="lead">{escape(description)}</p>' if description else "")
        + REVISIONS_SLOT
        + f'<p class="muted">{n_units} units, {n_couplings} couplings. '
        f'AHP weights: timing w<sub>T</sub> = {float(dims.get("timing", 0)):.3f}, precision '
        f'w<sub>P</sub> = {float(dims.get("precision", 0)):.3f}; consistency ratios '
        f'{float(cr.get("dimensions", 0)):.3f} (dimensions), {float(cr.get("states", 0)):.3f} (states). '
        f'Data: <a href="/v1/systems/{sid}/coupling{q}">coupling JSON</a>, '
        f'<a href="/v1/systems/{sid}/graph?format=graphml{q.replace("?", "&amp;")}">GraphML</a>.</p>'
        + picture
        + what_changed(shown, names)
        + '<div class="split"><div><h2>Coupling indices (SPEC §2)</h2>'
        + index_table(listed_units, names, n_units, unit_marks, notes) + "</div>"
        '<aside class="card details" id="unit-details" aria-labelledby="unit-details-heading">'
        '<h2 id="unit-details-heading">Unit (FRAM function)</h2>'
        f'<p class="muted">Select a unit in {"the drawing or " if drawn else ""}the table.</p></aside></div>'
        + '<div class="sr-only" id="system-live" aria-live="polite" aria-atomic="true"></div>'
        + json_script("unit-data", {"units": details, "states": list(STATES)})
        + ASSETS_DATA_SLOT
        + "</div>"
    )

