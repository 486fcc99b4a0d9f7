"""The asset page (``/ui/assets/{id}``): its shell, and each component's duty panel (SPEC §7,
docs/duty.md): the what-if form and the latest load records, with its lives and outlook."""

from __future__ import annotations

from html import escape
from typing import Any
from urllib.parse import quote

from app.ui.pages.lives import ComponentLives, lives_block
from app.ui.pages.shell import cycles_text, json_data


def asset_body(asset_id: str) -> str:
    """The asset page's shell: ui.js draws it from the JSON API and fetches each component's duty
    panel (:func:`duty_panels`) from ``data-duty-fragment``."""
    aid = escape(asset_id)
    duty = escape(f"/ui/fragments/assets/{quote(asset_id, safe='')}/duty")
    return (f'<div id="asset" data-asset-id="{aid}" data-duty-fragment="{duty}">'
            '<p class="muted">Loading the asset…</p></div>')


#: how the dashboard names each load kind (SPEC §7): symbol, unit, what it is
LOAD_KINDS: dict[str, tuple[str, str, str]] = {
    "delta_p_n": ("ΔP", "N", "force range"),
    "delta_sigma_mpa": ("Δσ", "MPa", "stress range"),
}
#: load records a duty panel lists at most per component (the latest ones; GET /loads has them all)
LISTED_LOAD_RECORDS = 20


def _number(v: float) -> str:
    """A load or stress ratio as the page shows it: six significant digits, thousands grouped."""
    return f"{float(v):,.6g}"


def _load_text(kind: str, value: float) -> str:
    return f"{_number(value)} {LOAD_KINDS.get(kind, ('', kind, ''))[1]}"


def creation_load(model: dict[str, Any]) -> tuple[str, float] | None:
    """(kind, value) of a component's creation load (``model.load``), or None when it names none."""
    for kind, value in (model.get("load") or {}).items():
        if kind in LOAD_KINDS and value is not None:
            return kind, float(value)
    return None


def _records_table(cid: str, model: dict[str, Any], records: list[dict[str, Any]], total: int) -> str:
    start = creation_load(model)
    rows = []
    if start is not None:
        ratio = model.get("stress_ratio")
        rows.append('<tr data-record="creation"><td class="num">0</td>'
                    f'<td class="num">{escape(_load_text(*start))}</td>'
                    f'<td class="num">{escape(_number(ratio)) if ratio is not None else "–"}</td>'
                    '<td colspan="3" class="muted">the creation load (<code>model.load</code>)</td></tr>')
    for r in records:
        ratio = r.get("stress_ratio")
        received = r.get("received_at")
        when = escape(received.strftime("%Y-%m-%d %H:%M UTC")) if received is not None else "–"
        rows.append(
            f'<tr data-record="{int(r["record_id"])}"><td class="num">{escape(cycles_text(r["cycles"]))}</td>'
            f'<td class="num">{escape(_load_text(r["kind"], r["value"]))}</td>'
            f'<td class="num">{escape(_number(ratio)) if ratio is not None else "–"}</td>'
            f'<td>{escape(r["id"]) if r.get("id") is not None else "–"}</td>'
            f'<td class="num">{int(r["record_id"])}</td>'
            f'<td class="when">{when}</td></tr>')
    shown = len(records)
    if total == 0:
        note = ('<p class="muted">No load records: the creation load holds. Declare the load history with '
                "<code>POST /v1/assets/{id}/loads</code> (docs/duty.md).</p>")
    elif shown < total:
        note = (f'<p class="muted" data-slot="load-records-capped">The {shown:,} latest of {total:,} records; '
                "<code>GET /v1/assets/{id}/loads</code> lists them all.</p>")
    else:
        note = f'<p class="muted">{total:,} record{"s" if total != 1 else ""}.</p>'
    return (
        f'<div data-slot="load-records" data-records="{total}"><h3>Load records</h3>'
        '<div class="scroll"><table class="data" data-table="load-records"><thead><tr>'
        '<th class="num" scope="col">from (cycles)</th><th class="num" scope="col">load</th>'
        '<th class="num" scope="col">stress ratio R</th><th scope="col">id</th>'
        '<th class="num" scope="col">record</th><th scope="col">received</th></tr></thead>'
        f'<tbody>{"".join(rows)}</tbody></table></div>{note}</div>'
    )


def _whatif_form(cid: str, kind: str, current: float | None) -> str:
    """The what-if form of a component: a load of ``kind`` and optionally its cycles, after which the
    forecast returns to ``current`` (the load now holding); ui.js POSTs it as a forecast."""
    symbol, unit, what = LOAD_KINDS[kind]
    c = escape(cid)
    now = escape(_load_text(kind, current)) if current is not None else "the current load"
    held = f' data-current="{float(current)!r}"' if current is not None else ""
    return (
        '<div class="whatif"><h3>What if? '
        '<span class="muted">a forecast under another duty; nothing is stored</span></h3>'
        f'<form data-whatif="{c}" data-kind="{escape(kind)}"{held} novalidate>'
        f'<p><label for="whatif-{c}-load">{escape(what)} {escape(symbol)}</label> '
        f'<input type="number" id="whatif-{c}-load" name="load" step="any" inputmode="decimal" required '
        f'aria-describedby="whatif-{c}-unit"> <span id="whatif-{c}-unit">{escape(unit)}</span></p>'
        f'<p><label for="whatif-{c}-cycles">for</label> '
        f'<input type="number" id="whatif-{c}-cycles" name="cycles" step="any" inputmode="numeric" '
        f'aria-describedby="whatif-{c}-then"> <span id="whatif-{c}-then">cycles, then back to '
        f'<span data-slot="current-load">{now}</span> (empty: until failure)</span></p>'
        '<p><button type="submit" class="primary">Forecast</button></p></form>'
        '<div data-slot="whatif-result" aria-live="polite"></div></div>'
    )


def duty_panels(components: list[tuple[str, dict[str, Any]]], records: dict[str, list[dict[str, Any]]],
                totals: dict[str, int], lives: dict[str, ComponentLives] | None = None,
                outlooks: dict[str, dict[str, Any] | None] | None = None) -> str:
    """Each component's duty panel on the asset page (docs/ui.md): the what-if form, in the kind of
    the load now holding (its latest record's, else the creation load's), and its latest load records;
    and, with ``lives``, each component's lives (:func:`lives_block`).

    ``components`` is (id, model) in the asset's order; ``records`` a component's latest
    :data:`LISTED_LOAD_RECORDS` records by cycles (``record_id``, ``id``, ``cycles``, ``kind``,
    ``value``, ``stress_ratio``, ``received_at``), ``totals`` how many it has; ``outlooks`` each
    component's future (:func:`app.services.outlook.outlook`: the crack's predictive band and the RUL
    histogram), as data for the asset page's charts (``data-outlook``).
    """
    out = []
    for cid, model in components:
        mine = records.get(cid, [])
        now = (mine[-1]["kind"], float(mine[-1]["value"])) if mine else creation_load(model)
        kind, value = now if now is not None else ("delta_sigma_mpa", None)
        if lives is not None and cid in lives:
            out.append(lives_block(cid, lives[cid]))
        if outlooks is not None and outlooks.get(cid) is not None:
            out.append(json_data("data-outlook", cid, outlooks[cid]))
        out.append(f'<section class="duty card" data-duty="{escape(cid)}" aria-label="duty of component {escape(cid)}">'
                   + _whatif_form(cid, kind, value) + _records_table(cid, model, mine, totals.get(cid, 0))
                   + "</section>")
    return f'<div id="duty-panels">{"".join(out)}</div>'
