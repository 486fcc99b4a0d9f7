"""The system page's index table (SPEC §2) and what its details panel shows of each unit."""

from __future__ import annotations

from html import escape
from typing import Any

from app.fram.definition import ASPECTS
from app.ui.fram_geometry import LETTER
from app.ui.fram_svg import CHANGE_TAGS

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


#: rows of the index table at most: a larger system lists its units of highest coupling loss
TABLE_MAX_ROWS = 500
#: names under "fed by" and "feeds" in a unit's details at most (the others are counted)
LISTED_NEIGHBOURS = 50


def shown_units(coupling: dict[str, Any]) -> list[dict[str, Any]]:
    """The index table's rows: every unit in definition order, or past :data:`TABLE_MAX_ROWS`
    units the ones of highest coupling loss (definition order on a tie)."""
    units = list(coupling["units"])
    if len(units) <= TABLE_MAX_ROWS:
        return units
    ranked = sorted(range(len(units)), key=lambda k: (-float(units[k]["coupling_loss"]), k))
    return [units[k] for k in ranked[:TABLE_MAX_ROWS]]


def _listed(names: list[str]) -> tuple[list[str], int]:
    return names[:LISTED_NEIGHBOURS], max(0, len(names) - LISTED_NEIGHBOURS)


def unit_details(units: list[dict[str, Any]], definition: dict[str, Any], names: dict[str, str],
                  graph: dict[str, Any] | None) -> dict[str, Any]:
    """What the details panel shows of each of ``units`` (their indices), in their order; without
    ``graph``, no neighbours (``in``/``out`` null)."""
    units_def = {u["id"]: u for u in definition.get("units", [])}
    fed_by: dict[str, list[str]] = {}
    feeds: dict[str, list[str]] = {}
    for e in graph["edges"] if graph is not None else []:
        fed_by.setdefault(e["target"], []).append(e["source"])
        feeds.setdefault(e["source"], []).append(e["target"])
    details = {}
    for u in units:
        uid = u["id"]
        d = units_def.get(uid)
        if d is None:
            continue
        (ins, more_in), (outs, more_out) = _listed(fed_by.get(uid, [])), _listed(feeds.get(uid, []))
        details[uid] = {
            "id": uid, "name": names.get(uid, uid),
            "subsystem": d.get("subsystem"), "component": d.get("component"),
            "description": d.get("description"),
            "aspects": {LETTER[a]: list(d.get(a) or []) for a in ASPECTS},
            "variability": d.get("variability") or {"timing": [1, 0, 0, 0], "precision": [1, 0, 0, 0]},
            "indices": u,
            "in": ins if graph is not None else None,
            "out": outs if graph is not None else None,
            **({"in_more": more_in} if more_in else {}),
            **({"out_more": more_out} if more_out else {}),
        }
    return details


def _change_tag(marks: list[str], notes: dict[str, str]) -> str:
    """A unit's change marks as text beside its id in a table: "+ added", with the words in full
    for a screen reader ("added in revision 2")."""
    return "".join(
        f' <span class="change-tag" data-change="{m}" title="{escape(notes.get(m, m))}">'
        f'<span aria-hidden="true">{escape(CHANGE_TAGS[m][0])} </span>{escape(CHANGE_TAGS[m][1])}'
        f'<span class="sr-only"> ({escape(notes.get(m, m))})</span></span>'
        for m in marks)


def index_table(shown: list[dict[str, Any]], names: dict[str, str], total: int,
                 marks: dict[str, list[str]] | None = None, notes: dict[str, str] | None = None) -> str:
    marks, notes = marks or {}, notes or {}
    rows = []
    for u in shown:
        cells = "".join(
            f'<td class="num" data-value="{float(u[key]):.12g}">'
            f'{(str(int(u[key])) if key == "degree" else f"{float(u[key]):.4f}")}</td>'
            for key, _, _ in INDEX_COLUMNS)
        uid = u["id"]
        mine = marks.get(uid, [])
        change = f' data-change="{" ".join(mine)}"' if mine else ""
        rows.append(f'<tr class="clickable" data-unit-row="{escape(uid)}"{change} tabindex="0">'
                    f'<td data-value="{escape(uid)}">{escape(uid)}{_change_tag(mine, notes)}</td>'
                    f'<td data-value="{escape(names.get(uid, uid))}">{escape(names.get(uid, uid))}</td>{cells}</tr>')
    heads = "".join(
        f'<th class="num" scope="col" title="{escape(tip)}"><button type="button" class="sort" data-key="{i + 2}">'
        f"{escape(label)}</button></th>"
        for i, (_, label, tip) in enumerate(INDEX_COLUMNS))
    capped = (f'<p class="muted" id="indices-capped">The {len(shown):,} units of highest coupling loss of '
              f"{total:,}; the coupling JSON has them all.</p>" if len(shown) < total else "")
    return (
        '<table class="data sortable" id="indices"><thead><tr>'
        '<th scope="col"><button type="button" class="sort" data-key="0">unit</button></th>'
        '<th scope="col"><button type="button" class="sort" data-key="1">name</button></th>'
        f"{heads}</tr></thead><tbody>{''.join(rows)}</tbody></table>{capped}"
    )
