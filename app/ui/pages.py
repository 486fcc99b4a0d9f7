"""HTML of the dashboard pages: plain Python strings, every inserted value escaped.

The pages are small shells plus server-rendered content where the server can know the
caller's tenant (open mode, or a request that carries a key, such as the fragments the
pages fetch). Data that changes (the fleet's risks, an asset's plots) is fetched by
``/ui/static/ui.js`` from the JSON API with the caller's key.
"""

from __future__ import annotations

import json
from html import escape
from typing import Any

from app import __version__
from app.fram.definition import ASPECTS, STATES
from app.ui.fram_svg import LETTER, fram_svg

STATIC = f"/ui/static/{{}}?v={__version__}"

INDEX_COLUMNS: list[tuple[str, str, str]] = [
    ("degree", "degree DC", "in- plus out-degree"),
    ("entropy", "entropy E", "local structure entropy"),
    ("influence_centrality", "influence EC", "combined influence centrality"),
    ("variability", "variability A", "AHP-weighted variability"),
    ("coupling_loss", "coupling loss CL", "coupling loss degree CL = EC·A"),
    ("coupling_index", "coupling index κ", "CL normalised over the system"),
    ("betweenness", "betweenness", "networkx betweenness (information)"),
    ("pagerank", "PageRank", "networkx PageRank (information)"),
]


def _json_script(element_id: str, data: Any) -> str:
    text = json.dumps(data, separators=(",", ":")).replace("<", "\\u003c").replace(">", "\\u003e")
    return f'<script type="application/json" id="{element_id}">{text}</script>'


def page(title: str, body: str, *, kind: str, auth: bool, attrs: dict[str, str] | None = None,
         status_note: str = "") -> str:
    """A whole document: header with navigation and key status, ``body`` in ``<main>``."""
    extra = "".join(f' data-{k}="{escape(v)}"' for k, v in (attrs or {}).items())
    return (
        "<!doctype html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{escape(title)} · Resonance</title>"
        f'<link rel="stylesheet" href="{STATIC.format("ui.css")}">'
        f'<link rel="icon" href="{STATIC.format("favicon.svg")}" type="image/svg+xml">'
        f'</head><body data-page="{kind}" data-auth="{"keys" if auth else "open"}"{extra}>'
        '<header class="top"><a class="brand" href="/ui/">Resonance</a>'
        '<nav aria-label="main"><a href="/ui/">Fleet</a><a href="/ui/#fleets-heading">Fleets</a>'
        '<a href="/docs">API docs</a></nav>'
        f'<span class="auth" id="auth-status">{escape(status_note)}</span></header>'
        f'<main id="main">{body}</main>'
        f'<script src="{STATIC.format("charts.js")}" defer></script>'
        f'<script src="{STATIC.format("ui.js")}" defer></script>'
        f'<script src="{STATIC.format("fleets.js")}" defer></script>'
        "</body></html>\n"
    )


def not_found_body(what: str) -> str:
    return (f'<h1 data-not-found="1">Not found</h1><p class="lead">{escape(what)} does not exist, or '
            'belongs to another tenant.</p><p><a href="/ui/">Back to the fleet</a></p>')


def loading_body(fragment: str | None = None) -> str:
    attr = f' data-fragment="{escape(fragment)}"' if fragment else ""
    return f'<div id="content"{attr}><p class="muted">Loading…</p></div>'


def fleet_body() -> str:
    return (
        '<h1>Fleet</h1><p class="lead">Every asset of your tenant, riskiest first: the probability '
        "that it fails within the horizon you pick (series system over its components).</p>"
        '<form class="toolbar" id="horizon-form"><label for="horizon">Horizon</label>'
        '<input type="number" id="horizon" name="horizon" min="1" step="any" value="100000" '
        'aria-describedby="horizon-unit"> <span id="horizon-unit">cycles</span>'
        '<button type="submit" class="primary">Apply</button>'
        '<span class="status" id="fleet-status" role="status"></span></form>'
        '<div id="assets"><p class="muted">Loading assets…</p></div>'
        '<h2>Open alerts</h2><div id="alerts"><p class="muted">Loading alerts…</p></div>'
        '<h2 id="fleets-heading">Fleets</h2><p class="muted">Groups of nominally identical components whose '
        "readings teach a new member its prior and noise levels.</p>"
        '<div id="fleets"><p class="muted">Loading fleets…</p></div>'
        '<h2>Systems</h2><div id="systems"><p class="muted">Loading systems…</p></div>'
    )


def asset_body(asset_id: str) -> str:
    return (
        f'<div id="asset" data-asset-id="{escape(asset_id)}"><p class="muted">Loading the asset…</p></div>'
    )


def fleet_fit_body(name: str) -> str:
    return f'<div id="fleet" data-fleet="{escape(name)}"><p class="muted">Loading the fleet…</p></div>'


def system_content(row_id: str, name: str, description: str | None, definition: dict[str, Any],
                   coupling: dict[str, Any], graph: dict[str, Any]) -> str:
    """The system page's content: the FRAM drawing, the sortable index table and the unit details."""
    units_def = {u["id"]: u for u in definition.get("units", [])}
    names = {n["id"]: n.get("name") or n["id"] for n in graph["nodes"]}
    rows = []
    for u in coupling["units"]:
        cells = "".join(
            f'<td class="num" data-value="{float(u[key]):.12g}">'
            f'{(str(int(u[key])) if key == "degree" else f"{float(u[key]):.4f}")}</td>'
            for key, _, _ in INDEX_COLUMNS)
        uid = u["id"]
        rows.append(f'<tr class="clickable" data-unit-row="{escape(uid)}" tabindex="0">'
                    f'<td data-value="{escape(uid)}">{escape(uid)}</td>'
                    f'<td data-value="{escape(names.get(uid, uid))}">{escape(names.get(uid, uid))}</td>{cells}</tr>')
    heads = "".join(
        f'<th class="num" scope="col" title="{escape(tip)}"><button type="button" class="sort" data-key="{i + 2}">'
        f"{escape(label)}</button></th>"
        for i, (_, label, tip) in enumerate(INDEX_COLUMNS))
    fed_by: dict[str, list[str]] = {}
    feeds: dict[str, list[str]] = {}
    for e in graph["edges"]:
        fed_by.setdefault(e["target"], []).append(e["source"])
        feeds.setdefault(e["source"], []).append(e["target"])
    indices = {u["id"]: u for u in coupling["units"]}
    details = {
        uid: {
            "id": uid, "name": names.get(uid, uid),
            "subsystem": d.get("subsystem"), "component": d.get("component"),
            "description": d.get("description"),
            "aspects": {LETTER[a]: list(d.get(a) or []) for a in ASPECTS},
            "variability": d.get("variability") or {"timing": [1, 0, 0, 0], "precision": [1, 0, 0, 0]},
            "indices": indices.get(uid, {}),
            "in": fed_by.get(uid, []),
            "out": feeds.get(uid, []),
        }
        for uid, d in units_def.items()
    }
    ahp = coupling.get("ahp", {})
    dims = ahp.get("dimension_weights", {})
    cr = ahp.get("consistency_ratio", {})
    return (
        f'<div id="system" data-system-id="{escape(row_id)}">'
        f"<h1>{escape(name)}</h1>"
        + (f'<p class="lead">{escape(description)}</p>' if description else "")
        + f'<p class="muted">{len(graph["nodes"])} functions, {len(graph["edges"])} couplings. '
        f'AHP weights: timing w<sub>T</sub> = {float(dims.get("timing", 0)):.3f}, precision '
        f'w<sub>P</sub> = {float(dims.get("precision", 0)):.3f}; consistency ratios '
        f'{float(cr.get("dimensions", 0)):.3f} (dimensions), {float(cr.get("states", 0)):.3f} (states). '
        f'Data: <a href="/v1/systems/{escape(row_id)}/coupling">coupling JSON</a>, '
        f'<a href="/v1/systems/{escape(row_id)}/graph?format=graphml">GraphML</a>.</p>'
        '<div class="drawing" id="drawing">'
        + fram_svg(definition, coupling, graph)
        + '</div><p class="muted">Click a hexagon or a row for the function\'s aspects and variability; '
        "hover a coupling for its shared labels and weight. When functions name their subsystem, "
        "a lane groups each subsystem.</p>"
        '<div class="split"><div><h2>Coupling indices (SPEC §2)</h2>'
        '<table class="data sortable" id="indices"><thead><tr>'
        '<th scope="col"><button type="button" class="sort" data-key="0">unit</button></th>'
        '<th scope="col"><button type="button" class="sort" data-key="1">name</button></th>'
        f"{heads}</tr></thead><tbody>{''.join(rows)}</tbody></table></div>"
        '<aside class="card details" id="unit-details" aria-live="polite"><h2>Function</h2>'
        '<p class="muted">Select a function in the drawing or the table.</p></aside></div>'
        + _json_script("unit-data", {"units": details, "states": list(STATES)})
        + "</div>"
    )


def systems_missing_body() -> str:
    return not_found_body("This system")
