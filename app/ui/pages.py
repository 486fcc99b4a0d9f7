"""HTML of the dashboard pages: plain Python strings, every inserted value escaped.

The pages are small shells plus server-rendered content where the server can know the
caller's tenant (open mode, or a request that carries a key, such as the fragments the
pages fetch). Data that changes (the fleet's risks, an asset's plots) is fetched by
``/ui/static/ui.js`` from the JSON API with the caller's key.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime
from html import escape
from typing import Any
from urllib.parse import quote

from app import __version__
from app.fram.definition import ASPECTS, STATES
from app.ui.fram_svg import ASSETS_SLOT, CHANGE_TAGS, LETTER, fram_svg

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
        '<a class="skip-link" href="#main">Skip to the content</a>'
        '<header class="top"><a class="brand" href="/ui/">Resonance</a>'
        '<nav aria-label="main"><a href="/ui/">Fleet</a><a href="/ui/#fleets-heading">Fleets</a>'
        '<a href="/ui/alerts">Alerts</a><a href="/docs">API docs</a></nav>'
        f'<span class="auth" id="auth-status">{escape(status_note)}</span></header>'
        f'<main id="main" tabindex="-1">{body}</main>'
        f'<script src="{STATIC.format("charts.js")}" defer></script>'
        + (f'<script src="{STATIC.format("system.js")}" defer></script>' if kind == "system" else "")
        + f'<script src="{STATIC.format("ui.js")}" defer></script>'
        f'<script src="{STATIC.format("fleets.js")}" defer></script>'
        f'<script src="{STATIC.format("alerts.js")}" defer></script>'
        "</body></html>\n"
    )


def not_found_body(what: str) -> str:
    return (f'<h1 data-not-found="1">Not found</h1><p class="lead">{escape(what)} does not exist, or '
            'belongs to another tenant.</p><p><a href="/ui/">Back to the fleet</a></p>')


def loading_body(fragment: str | None = None) -> str:
    attr = f' data-fragment="{escape(fragment)}"' if fragment else ""
    return f'<div id="content"{attr}><p class="muted">Loading…</p></div>'


def fleet_body() -> str:
    """The overview's shell: ui.js fills the table from ``GET /v1/assets/summary`` (one request for the
    whole table) and keeps it live from ``/ui/events``."""
    return (
        '<h1>Fleet</h1><p class="lead">Every asset of your tenant, the first to fail on top: ranked by the 5 % '
        "quantile of its remaining useful life (the life 95 % of its posterior outlasts), with the component "
        "that drives it, that component's crack against its critical length, and the probability that the asset "
        "(the series system of its components) fails within the horizon.</p>"
        '<form class="toolbar" id="horizon-form"><label for="horizon">Horizon</label>'
        '<input type="number" id="horizon" name="horizon" min="1" step="any" '
        'aria-describedby="horizon-unit horizon-note"> <span id="horizon-unit">cycles</span>'
        '<button type="submit" class="primary">Apply</button>'
        '<span class="muted" id="horizon-note"></span>'
        '<span class="status" id="fleet-status"></span></form>'
        '<div id="horizon-hint"></div>'
        '<form class="toolbar filters" id="fleet-filters" role="search" aria-label="Filter the assets">'
        '<span class="field"><label for="filter-name">Name</label>'
        '<input type="search" id="filter-name" name="q" autocomplete="off"></span>'
        '<span class="field"><label for="filter-fleet">Fleet</label>'
        '<select id="filter-fleet" name="fleet"><option value="">all</option></select></span>'
        '<span class="field"><label for="filter-system">System</label>'
        '<select id="filter-system" name="system"><option value="">all</option></select></span>'
        '<span class="field"><label for="filter-state">State</label><select id="filter-state" name="state">'
        '<option value="">all</option><option value="inspected">inspected</option>'
        '<option value="never">never inspected</option></select></span>'
        '<span class="field"><label for="filter-records">Test records</label><select id="filter-records" '
        'name="records"><option value="">hidden</option><option value="shown">shown</option>'
        '<option value="only">only</option></select></span>'
        '<span class="status" id="filter-count"></span></form>'
        '<div class="sr-only" id="fleet-live" aria-live="polite" aria-atomic="true"></div>'
        '<div id="assets" class="scroll table-scroll"><p class="muted">Loading assets…</p></div>'
        '<h2 id="alerts-heading">Open alerts</h2><p class="muted">By asset, the first to fail first; the '
        '<a href="/ui/alerts">alerts page</a> has the rules, the event feed and the webhook deliveries.</p>'
        '<div id="alerts"><p class="muted">Loading alerts…</p></div>'
        '<h2 id="fleets-heading">Fleets</h2><p class="muted">Groups of nominally identical components whose '
        "readings teach a new member its prior and noise levels.</p>"
        '<div id="fleets" class="scroll table-scroll"><p class="muted">Loading fleets…</p></div>'
        '<h2>Systems</h2><div id="systems" class="scroll table-scroll"><p class="muted">Loading systems…</p></div>'
    )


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


def _cycles(v: float) -> str:
    v = float(v)
    return f"{int(v):,}" if v.is_integer() else f"{v:,.1f}"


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
            f'<tr data-record="{int(r["record_id"])}"><td class="num">{escape(_cycles(r["cycles"]))}</td>'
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
            out.append(_json_data("data-outlook", cid, outlooks[cid]))
        out.append(f'<section class="duty card" data-duty="{escape(cid)}" aria-label="duty of component {escape(cid)}">'
                   + _whatif_form(cid, kind, value) + _records_table(cid, model, mine, totals.get(cid, 0))
                   + "</section>")
    return f'<div id="duty-panels">{"".join(out)}</div>'


# --- lives (SPEC §8): renewals and reconfigurations of a component ---

@dataclass(frozen=True)
class ComponentLives:
    """What the asset page shows of a component's lives: its settings now and as created (``initial``,
    None while no life record changed them), whether its unit was removed, and its life records
    (:func:`app.services.life_records.public`), oldest first."""

    unit_id: str | None
    n_particles: int
    disturbance_scale: float
    unit_removed: bool
    initial: dict[str, Any] | None
    records: list[dict[str, Any]]

    @property
    def life(self) -> int:
        return 1 + sum(1 for r in self.records if r["kind"] == "renewal")

    @property
    def since(self) -> float:
        """Where the current life started (the last renewal's cycles; 0 for the first life)."""
        return max((float(r["cycles"]) for r in self.records if r["kind"] == "renewal"), default=0.0)


def _scale(v: float | None) -> str:
    return "–" if v is None else f"{float(v):.3g}"


def life_mark(r: dict[str, Any]) -> dict[str, Any]:
    """A life record as a mark on the crack chart's cycle axis: a short ``label`` ("repair → life 2",
    "reconfigured 2,000 → 3,100 particles") and the whole record in words (``tip``)."""
    cycles = float(r["cycles"])
    if r["kind"] == "renewal":
        kind = r.get("renewal") or "renewal"
        crack = r.get("crack_m") or {}
        label = f"{kind} → life {int(r['life'])}"
        tip = (f"{kind} at {_cycles(cycles)} cycles: life {int(r['life'])} starts"
               + (f" from a crack of {float(crack['mean']) * 1000:.3f} ± {float(crack.get('sd') or 0) * 1000:.3f} mm"
                  if "mean" in crack else ""))
        if r.get("note"):
            tip += f" ({r['note']})"
    else:
        n, ds = r.get("n_particles") or {}, r.get("disturbance_scale") or {}
        moves = []
        if n.get("before") != n.get("after"):
            moves.append(f"{_count(n.get('before'))} → {_count(n.get('after'))} particles")
        if ds.get("before") != ds.get("after"):
            moves.append(f"disturbance scale {_scale(ds.get('before'))} → {_scale(ds.get('after'))}")
        label = "reconfigured " + (moves[0] if moves else "(no change)")
        cause = (f"system revision {r['revision']}" if r.get("cause") == "revision"
                 else f"rebound to unit {r['unit_id']}" if r.get("cause") == "rebinding" and r.get("unit_id")
                 else "unbound from its unit" if r.get("cause") == "rebinding" else "reconfiguration")
        tip = f"reconfigured at {_cycles(cycles)} cycles by {cause}: " + (", ".join(moves) or "no change")
    return {"record_id": int(r["record_id"]), "kind": r["kind"], "cycles": cycles, "life": int(r["life"]),
            "label": label, "tip": tip}


def _count(v: float | None) -> str:
    return "–" if v is None else f"{int(round(float(v))):,}"


def _json_data(attr: str, key: str, data: Any) -> str:
    text = json.dumps(data, separators=(",", ":")).replace("<", "\\u003c").replace(">", "\\u003e")
    return f'<script type="application/json" {attr}="{escape(key)}">{text}</script>'


def lives_block(cid: str, lives: ComponentLives) -> str:
    """A component's lives on the asset page (docs/ui.md): its life now and where it started, a
    ``unit removed`` badge, its particle count as created and now (once a reconfiguration changed
    it), and its renewals and reconfigurations, as a table (the text alternative of the crack
    chart's marks) and as data for those marks (``data-life-marks``)."""
    c = escape(cid)
    since = "since creation" if lives.life == 1 else f"since {_cycles(lives.since)} cycles"
    removed = (' <span class="badge warn" data-slot="unit-removed">unit removed</span> <span class="muted">a '
               f"revision of the system removed unit {escape(lives.unit_id or '–')}; the component keeps its last "
               "settings</span>" if lives.unit_removed else "")
    settings = []
    initial = lives.initial or {}
    if initial.get("n_particles") is not None and int(initial["n_particles"]) != lives.n_particles:
        settings.append(f"particles {_count(initial['n_particles'])} at creation → {lives.n_particles:,} now")
    elif initial:
        settings.append(f"particles {lives.n_particles:,} (as created)")
    if initial.get("disturbance_scale") is not None and float(initial["disturbance_scale"]) != lives.disturbance_scale:
        settings.append(f"disturbance scale {_scale(initial['disturbance_scale'])} → {_scale(lives.disturbance_scale)}")
    if initial and initial.get("unit_id") != lives.unit_id:
        settings.append(f"unit {escape(initial.get('unit_id') or 'none')} → {escape(lives.unit_id or 'none')}")
    particles = (f'<span data-slot="particles" data-initial="{int(initial["n_particles"])}" '
                 f'data-now="{lives.n_particles}"> · {escape("; ".join(settings))}</span>'
                 if initial.get("n_particles") is not None else '<span data-slot="particles"></span>')
    marks = [life_mark(r) for r in lives.records]
    rows = "".join(
        f'<tr data-life-record="{m["record_id"]}" data-kind="{escape(m["kind"])}">'
        f'<td class="num">{_cycles(m["cycles"])}</td><td>{escape(m["label"])}</td>'
        f'<td class="num">{m["life"]}</td><td>{escape(m["tip"])}</td></tr>'
        for m in marks)
    table = (
        f'<details data-slot="life-records" data-records="{len(marks)}"><summary>Renewals and reconfigurations '
        f'({len(marks)}, marked on the crack chart)</summary><table data-table="life-records"><thead><tr>'
        '<th class="num" scope="col">at (cycles)</th><th scope="col">mark</th><th class="num" scope="col">life</th>'
        f'<th scope="col">what happened</th></tr></thead><tbody>{rows}</tbody></table></details>'
        if marks else '<div data-slot="life-records" data-records="0"></div>')
    return (
        f'<div class="lives" data-lives="{c}" data-life="{lives.life}" data-life-since="{lives.since!r}">'
        f'<p data-slot="life"><strong>life {lives.life}</strong>, {escape(since)}{removed}</p>'
        f"{particles}{table}{_json_data('data-life-marks', cid, marks)}</div>"
    )


#: the engine events a rule can be raised by, in the words the rule form offers them (docs/alerts.md)
ENGINE_EVENTS: tuple[tuple[str, str], ...] = (
    ("forced", "a reading is forced (applied as it is)"),
    ("robust", "a reading is an outlier (applied robustly)"),
    ("degenerate", "the filter degenerates"),
    ("rate_shift", "an undeclared growth-rate shift is detected"),
    ("rebuilt", "the asset is rebuilt"),
)


def _field(name: str, label: str, control: str, shown_for: str = "", unit: str = "") -> str:
    """One labelled control of the rule form; ``shown_for`` names the scope or condition it belongs to
    (alerts.js hides the others)."""
    extra = f' data-for="{escape(shown_for)}"' if shown_for else ""
    tail = f' <span class="unit">{escape(unit)}</span>' if unit else ""
    return f'<span class="field"{extra}><label for="rule-{name}">{label}</label>{control}{tail}</span>'


def _number_input(name: str, field: str, value: str = "") -> str:
    default = f' value="{escape(value)}"' if value else ""
    return f'<input type="number" id="rule-{name}" name="{field}" step="any"{default}>'


def alerts_body() -> str:
    """The alerts page's shell (``/ui/alerts``): its open alerts, its rule form and rules, its event feed
    and its webhooks' deliveries are filled by alerts.js from the public API with the caller's key."""
    events = "".join(f'<option value="{k}">{escape(words)}</option>' for k, words in ENGINE_EVENTS)
    form = (
        '<form class="rule-form card" id="rule-form" novalidate aria-labelledby="rule-form-heading">'
        '<h3 id="rule-form-heading">New rule</h3><div class="fields">'
        + _field("scope", "Applies to", '<select id="rule-scope" name="scope"><option value="all">every asset</option>'
                 '<option value="asset">one asset</option><option value="fleet">a fleet</option></select>')
        + _field("asset", "Asset", '<select id="rule-asset" name="asset_id"></select>', "asset")
        + _field("fleet", "Fleet", '<input type="text" id="rule-fleet" name="fleet" autocomplete="off">', "fleet")
        + _field("component", 'Component <span class="muted">(optional)</span>',
                 '<input type="text" id="rule-component" name="component" autocomplete="off">')
        + _field("kind", "Condition", '<select id="rule-kind" name="kind">'
                 '<option value="crack_mean_m">crack (posterior mean) at least</option>'
                 '<option value="failure_probability">P(failure within a horizon) at least</option>'
                 '<option value="rul_quantile">a RUL quantile at most</option>'
                 '<option value="engine_event">an engine event</option></select>')
        + _field("crack", "Crack at least", _number_input("crack", "crack_mm"), "crack_mean_m", "mm")
        + _field("horizon", "Within", _number_input("horizon", "horizon_cycles"), "failure_probability", "cycles")
        + _field("probability", "Probability at least", _number_input("probability", "probability_pct"),
                 "failure_probability", "%")
        + _field("q", "Quantile", _number_input("q", "q_pct", "5"), "rul_quantile", "%")
        + _field("at-most", "RUL at most", _number_input("at-most", "at_most"), "rul_quantile", "cycles")
        + _field("event", "Event", f'<select id="rule-event" name="engine_event">{events}</select>', "engine_event")
        + _field("hysteresis", "Hysteresis", _number_input("hysteresis", "hysteresis_pct", "10"), "", "% of the level")
        + '</div><div class="toolbar"><button type="submit" class="primary" id="rule-create">Create rule</button>'
        '<span class="status" id="rule-status" role="status"></span></div>'
        '<div id="rule-error"></div></form>'
    )
    return (
        '<h1>Alerts</h1><p class="lead">The alerts open now, the rules that raise them, every event they raised '
        "or cleared, and what each webhook was sent. Levels are in the units of the charts: cracks in mm, "
        "lives in cycles.</p>"
        '<div class="sr-only" id="alerts-live" aria-live="polite" aria-atomic="true"></div>'
        '<h2 id="open-heading">Open alerts</h2><div id="open-alerts"><p class="muted">Loading alerts…</p></div>'
        '<h2 id="rules-heading">Rules</h2>' + form
        + '<div id="rules" class="scroll table-scroll"><p class="muted">Loading rules…</p></div>'
        '<h2 id="feed-heading">Event feed</h2><p class="muted">Newest first; new events appear as they are '
        "raised or cleared.</p>"
        '<div id="event-feed" class="scroll table-scroll"><p class="muted">Loading events…</p></div>'
        '<h2 id="webhooks-heading">Webhook deliveries</h2>'
        '<div id="webhooks"><p class="muted">Loading webhooks…</p></div>'
    )


def fleet_fit_body(name: str) -> str:
    return f'<div id="fleet" data-fleet="{escape(name)}"><p class="muted">Loading the fleet…</p></div>'


#: rows of the index table at most: a larger system lists its units of highest coupling loss
TABLE_MAX_ROWS = 500
#: names under "fed by" and "feeds" in a unit's details at most (the others are counted)
LISTED_NEIGHBOURS = 50


def _shown_units(coupling: dict[str, Any]) -> list[dict[str, Any]]:
    """The index table's rows: every unit in definition order, or past :data:`TABLE_MAX_ROWS`
    units the ones of highest coupling loss (definition order on a tie)."""
    units = list(coupling["units"])
    if len(units) <= TABLE_MAX_ROWS:
        return units
    ranked = sorted(range(len(units)), key=lambda k: (-float(units[k]["coupling_loss"]), k))
    return [units[k] for k in ranked[:TABLE_MAX_ROWS]]


def _listed(names: list[str]) -> tuple[list[str], int]:
    return names[:LISTED_NEIGHBOURS], max(0, len(names) - LISTED_NEIGHBOURS)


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


def _unit_details(units: list[dict[str, Any]], definition: dict[str, Any], names: dict[str, str],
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


def _index_table(shown: list[dict[str, Any]], names: dict[str, str], total: int,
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


# --- revisions (SPEC §8.1): the picker, the change marks and what changed ---

#: where the revision picker goes in a system page's content (rendered per request: the list of
#: revisions grows, the content of one revision does not)
REVISIONS_SLOT = "<!--revision-picker-->"
#: revisions the picker lists at most (the latest ones, and the one shown)
LISTED_REVISIONS = 100
FIRST_REVISION_SUMMARY = "initial revision"


@dataclass(frozen=True)
class RevisionEntry:
    """One revision as the picker lists it."""

    revision: int
    created_at: datetime | None
    summary: str | None


@dataclass(frozen=True)
class Shown:
    """The revision a system page shows: its number, the system's current one, what changed from
    the previous revision (None for the first) and what the next one changes (None for the last)."""

    revision: int
    current: int
    changes: dict[str, Any] | None = None
    next_changes: dict[str, Any] | None = None

    @property
    def query(self) -> int | None:
        """The ``?revision=`` an API link of this page names (None for the current revision)."""
        return None if self.revision == self.current else self.revision


def _when(at: datetime | None) -> str:
    return at.strftime("%Y-%m-%d %H:%M UTC") if at is not None else "–"


def revision_picker(row_id: str, revisions: list[RevisionEntry], shown: int, current: int, total: int) -> str:
    """The picker: a form that GETs the system page with ``?revision=``, listing ``revisions``
    (newest first) with their dates and summaries; it works without a script."""
    sid = quote(row_id, safe="")
    options = []
    for r in revisions:
        summary = r.summary or FIRST_REVISION_SUMMARY
        tail = " (current)" if r.revision == current else ""
        selected = " selected" if r.revision == shown else ""
        options.append(f'<option value="{r.revision}"{selected} data-summary="{escape(summary)}">'
                       f"{r.revision} · {escape(_when(r.created_at))} · {escape(summary)}{tail}</option>")
    capped = (f' <span class="muted" data-slot="revisions-capped">{len(revisions):,} of {total:,} revisions listed '
              "(the latest and the one shown); <code>GET /v1/systems/{id}/revisions</code> lists them all</span>"
              if len(revisions) < total else "")
    return (
        f'<form class="toolbar revisions" id="revision-picker" method="get" action="/ui/systems/{escape(sid)}">'
        '<label for="revision">Revision</label>'
        f'<select id="revision" name="revision" aria-describedby="revision-shown">{"".join(options)}</select>'
        '<button type="submit">Show</button>'
        f'<span class="status" id="revision-shown">showing revision {shown} of {current}'
        f'{" (the current one)" if shown == current else ""}</span>{capped}</form>'
    )


def with_picker(content: str, picker: str) -> str:
    """A system page's content with its revision picker in place."""
    return content.replace(REVISIONS_SLOT, picker, 1)


#: the drawing's zoom buttons (shown by system.js, which does the zooming and panning)
DRAWING_TOOLS = (
    '<div class="toolbar drawing-tools" id="drawing-tools" role="toolbar" aria-label="zoom the drawing" '
    'aria-controls="drawing" hidden>'
    '<button type="button" data-zoom="out" aria-label="Zoom out">−</button>'
    '<button type="button" data-zoom="in" aria-label="Zoom in">+</button>'
    '<button type="button" data-zoom="fit">Fit</button>'
    '<button type="button" data-zoom="actual">100 %</button>'
    '<span class="muted" id="zoom-level" aria-live="off"></span></div>')
#: where the system page's list of bound assets goes (:func:`with_assets`), for the unit details
ASSETS_DATA_SLOT = "<!--bound-assets-->"
#: what each health level shows on a hexagon's badge beside its colour, and says in words
HEALTH_SIGNS: dict[str, tuple[str, str]] = {
    "critical": ("!!", "critical: crack at or past 80 % of its critical length"),
    "watch": ("!", "watch: crack at or past 50 % of its critical length"),
    "good": ("✓", "good: crack under half its critical length"),
    "uninspected": ("?", "never inspected: figures from the prior"),
}


def _said_component(b: dict[str, Any]) -> str:
    ratio = b.get("crack_ratio")
    rul = b.get("rul_q05_cycles")
    return (f"{b['asset_name']} ({b['component_id']}): "
            + (f"crack {100 * ratio:.0f} % of critical" if ratio is not None else "crack unknown")
            + (f", RUL 5 % {_cycles(rul)} cycles" if rul is not None else ", RUL 5 % beyond reach"))


def assets_badge(unit_id: str, bound: list[dict[str, Any]]) -> str:
    """A unit's badge on its hexagon (in the hexagon's own coordinates, its centre at 0, 0): how many
    assets are bound to it, coloured and signed by the worst health among their components, a link to
    the page of the asset of that component (``bound`` worst first)."""
    worst = bound[0]
    assets = list(dict.fromkeys(b["asset_id"] for b in bound))
    sign, words = HEALTH_SIGNS[worst["health"]]
    text = f"{sign} {len(assets)} asset{'s' if len(assets) > 1 else ''}"
    w = 5.2 * len(text) + 8
    label = (f"unit {unit_id}: {len(assets)} bound asset{'s' if len(assets) > 1 else ''}, worst "
             f"{_said_component(worst)}; {words}. Opens {worst['asset_name']}'s page.")
    listed = "; ".join(_said_component(b) for b in bound[:8]) + ("; …" if len(bound) > 8 else "")
    href = f"/ui/assets/{quote(worst['asset_id'], safe='')}"
    return (f'<a class="asset-badge" href="{escape(href)}" data-asset-id="{escape(worst["asset_id"])}" '
            f'data-health="{worst["health"]}" aria-label="{escape(label)}"><title>{escape(listed)}</title>'
            f'<rect x="{-w / 2:.1f}" y="-47" width="{w:.1f}" height="13" rx="6.5"/>'
            f'<text x="0" y="-37.5">{escape(text)}</text></a>')


def with_assets(content: str, bound: list[dict[str, Any]]) -> str:
    """A system page's content with each hexagon's bound assets (the dicts of
    :class:`app.services.bound_assets.BoundComponent`, worst first) shown on it and listed for the
    unit details; units the drawing does not have are only listed."""
    by_unit: dict[str, list[dict[str, Any]]] = {}
    for b in bound:
        by_unit.setdefault(b["unit_id"], []).append(b)
    for uid, items in by_unit.items():
        slot = ASSETS_SLOT.format(uid=escape(uid))
        at = content.find(slot)
        if at < 0:
            continue
        end = content.find("></g>", at)
        if end < 0:
            continue
        content = content[:end + 1] + assets_badge(uid, items) + content[end + 1:]
    data = {uid: [{k: b[k] for k in ("asset_id", "asset_name", "component_id", "health", "crack_ratio",
                                      "rul_q05_cycles")} for b in items] for uid, items in by_unit.items()}
    return content.replace(ASSETS_DATA_SLOT, _json_script("bound-assets", data), 1)


def change_marks(shown: Shown) -> tuple[dict[str, list[str]], dict[tuple[str, str], list[str]], dict[str, str]]:
    """The marks of the shown revision's drawing and table: units and couplings added or edited since
    the previous revision, and those the next revision removes; and each mark in words."""
    units: dict[str, list[str]] = {}
    couplings: dict[tuple[str, str], list[str]] = {}
    if shown.changes is not None:
        for uid in shown.changes["units"]["added"]:
            units.setdefault(uid, []).append("added")
        for uid in shown.changes["units"]["edited"]:
            units.setdefault(uid, []).append("edited")
        for e in shown.changes["couplings"]["added"]:
            couplings.setdefault((e["source"], e["target"]), []).append("added")
        for e in shown.changes["couplings"].get("changed", []):
            couplings.setdefault((e["source"], e["target"]), []).append("edited")
    if shown.next_changes is not None:
        for uid in shown.next_changes["units"]["removed"]:
            units.setdefault(uid, []).append("removed-next")
        for e in shown.next_changes["couplings"]["removed"]:
            couplings.setdefault((e["source"], e["target"]), []).append("removed-next")
    r = shown.revision
    notes = {"added": f"added in revision {r}", "edited": f"edited in revision {r}",
             "removed-next": f"removed in revision {r + 1}"}
    return units, couplings, notes


def _legend(used: set[str], shown: Shown) -> str:
    """What each change mark means, in words; only the marks the page uses."""
    r = shown.revision
    meaning = {
        "added": (f"added in revision {r}", "a green outline; a coupling drawn green with a halo"),
        "edited": (f"edited in revision {r} (its definition changed)", "a purple outline; a coupling with a halo"),
        "removed-next": (f"removed in revision {r + 1} (still part of this one)",
                         "a dashed red outline; a coupling drawn dashed red"),
    }
    items = "".join(
        f'<li data-change="{m}"><span class="swatch" data-change="{m}" aria-hidden="true"></span>'
        f'<span class="change-tag" data-change="{m}">{escape(CHANGE_TAGS[m][0])} {escape(CHANGE_TAGS[m][1])}</span> '
        f"{escape(meaning[m][0])} <span class=\"muted\">({escape(meaning[m][1])})</span></li>"
        for m in ("added", "edited", "removed-next") if m in used)
    if not items:
        return ""
    return f'<ul class="change-legend" id="change-legend" aria-label="What the change marks mean">{items}</ul>'


def _edge_cells(e: dict[str, Any]) -> str:
    return (f'<td>{escape(e["source"])} → {escape(e["target"])}</td>'
            f'<td>{escape(", ".join(e.get("labels") or []) or "added by hand")}</td>'
            f'<td>{escape(", ".join(e.get("aspects") or []) or "input")}</td>'
            f'<td class="num">{float(e.get("weight", 1.0)):g}</td>')


def _couplings_changed(changes: dict[str, Any], revision: int) -> str:
    """The couplings added, changed and removed since the previous revision (removed ones are not in
    the drawing, so this table is the only place that shows them)."""
    c = changes["couplings"]
    rows = ([f'<tr data-coupling-change="removed"><td>removed</td>{_edge_cells(e)}</tr>' for e in c["removed"]]
            + [f'<tr data-coupling-change="added"><td>added</td>{_edge_cells(e)}</tr>' for e in c["added"]]
            + [f'<tr data-coupling-change="changed"><td>changed</td>{_edge_cells(e["after"])}</tr>'
               for e in c.get("changed", [])])
    if not rows:
        return f'<p class="muted" id="couplings-unchanged">No coupling changed from revision {revision - 1}.</p>'
    return (
        f'<h3 id="couplings-changed-heading">Couplings changed from revision {revision - 1}</h3>'
        '<div class="scroll"><table class="data" id="couplings-changed" aria-labelledby="couplings-changed-heading">'
        '<thead><tr><th scope="col">change</th><th scope="col">coupling</th><th scope="col">shared labels</th>'
        '<th scope="col">aspects entered</th><th class="num" scope="col">weight z</th></tr></thead>'
        f'<tbody>{"".join(rows)}</tbody></table></div>'
    )


def _cl(v: float | None) -> str:
    return "–" if v is None else f"{float(v):.4f}"


_NOT_HERE = '<span class="muted">not in this revision</span>'


def _coupling_loss_changed(changes: dict[str, Any], names: dict[str, str], revision: int) -> str:
    """Per unit whose status or coupling loss changed: CL before → after (SPEC §2.3); the others are
    counted. At most :data:`TABLE_MAX_ROWS` rows, the largest changes first past that."""
    moved = [u for u in changes["per_unit"] if u["status"] != "unchanged" or "coupling_loss" in u["changed"]]
    kept = len(changes["per_unit"]) - len(moved)
    if len(moved) > TABLE_MAX_ROWS:
        def size(u: dict[str, Any]) -> float:
            b, a = u["coupling_loss"]["before"], u["coupling_loss"]["after"]
            return float("inf") if a is None or b is None else abs(float(a) - float(b))
        moved = sorted(moved, key=lambda u: -size(u))[:TABLE_MAX_ROWS]
    status_words = {"added": "+ added", "removed": "− removed", "edited": "~ edited", "unchanged": "–"}
    rows = []
    for u in moved:
        b, a = u["coupling_loss"]["before"], u["coupling_loss"]["after"]
        delta = "–" if a is None or b is None else f"{float(a) - float(b):+.4f}"
        rows.append(
            f'<tr data-unit-change="{escape(u["id"])}" data-status="{escape(u["status"])}">'
            f'<td>{escape(u["id"])}</td><td>{escape(names[u["id"]]) if u["id"] in names else _NOT_HERE}</td>'
            f'<td>{escape(status_words.get(u["status"], u["status"]))}</td>'
            f'<td class="num">{_cl(b)}</td><td class="num">{_cl(a)}</td><td class="num">{delta}</td></tr>')
    keep = "s keep their" if kept != 1 else " keeps its"
    note = f'<p class="muted">{kept:,} other unit{keep} coupling loss.</p>' if kept else ""
    if not rows:
        return '<p class="muted" id="coupling-loss-unchanged">No unit\'s coupling loss changed.</p>'
    return (
        f'<h3 id="coupling-loss-changed-heading">Coupling loss CL, revision {revision - 1} → {revision}</h3>'
        '<div class="scroll"><table class="data" id="coupling-loss-changed" '
        'aria-labelledby="coupling-loss-changed-heading"><thead><tr><th scope="col">unit</th><th scope="col">name</th>'
        f'<th scope="col">change</th><th class="num" scope="col">CL in {revision - 1}</th>'
        f'<th class="num" scope="col">CL in {revision}</th><th class="num" scope="col">difference</th></tr></thead>'
        f'<tbody>{"".join(rows)}</tbody></table></div>{note}'
    )


def _what_changed(shown: Shown, names: dict[str, str]) -> str:
    """What changed from the previous revision: a line, the couplings and the coupling losses."""
    if shown.changes is None:
        return ""
    ch, r = shown.changes, shown.revision
    removed = ch["units"]["removed"]
    gone = f' Removed: {escape(", ".join(removed))}.' if removed else ""
    return (
        '<section class="card changes" id="revision-changes" aria-labelledby="revision-changes-heading">'
        f'<h2 id="revision-changes-heading">What changed from revision {r - 1}</h2>'
        f'<p data-slot="revision-summary">{escape(ch.get("summary", ""))}.{gone}</p>'
        + _couplings_changed(ch, r) + _coupling_loss_changed(ch, names, r) + "</section>"
    )


def system_content(row_id: str, name: str, description: str | None, definition: dict[str, Any],
                   coupling: dict[str, Any], graph: dict[str, Any] | None,
                   drawing_limits: tuple[int, int] | None = None, n_couplings: int | None = None,
                   shown: Shown | None = None) -> str:
    """The system page's content: the FRAM drawing, the sortable index table and the unit details.

    With ``drawing_limits`` = (units, couplings), a larger system gets a summary instead of
    the drawing (docs/ui.md); the table shows at most :data:`TABLE_MAX_ROWS` units either way.
    Without ``graph`` (a system too large to draw, whose network is not read; ``n_couplings``
    then gives its size) the details name no neighbours. ``shown`` says which revision this is:
    its changes are marked, and tabled under the drawing; the content holds
    :data:`REVISIONS_SLOT` where the picker goes (:func:`with_picker`).
    """
    shown = shown or Shown(revision=1, current=1)
    n_units = len(coupling["units"])
    n_couplings = len(graph["edges"]) if graph is not None else int(n_couplings or 0)
    drawn = graph is not None and (
        drawing_limits is None or (n_units <= drawing_limits[0] and n_couplings <= drawing_limits[1]))
    names = ({n["id"]: n.get("name") or n["id"] for n in graph["nodes"]} if graph is not None
             else {u["id"]: u.get("name") or u["id"] for u in definition.get("units", [])})
    shown_units = _shown_units(coupling)
    # a drawn unit can be clicked whether or not its row is shown
    details = _unit_details(coupling["units"] if drawn else shown_units, definition, names, graph)
    unit_marks, coupling_marks, notes = change_marks(shown)
    used = {m for ms in unit_marks.values() for m in ms} | (
        {m for ms in coupling_marks.values() for m in ms} if drawn else set())
    ahp = coupling.get("ahp", {})
    dims = ahp.get("dimension_weights", {})
    cr = ahp.get("consistency_ratio", {})
    legend = _legend(used, shown)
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
        + _what_changed(shown, names)
        + '<div class="split"><div><h2>Coupling indices (SPEC §2)</h2>'
        + _index_table(shown_units, names, n_units, unit_marks, notes) + "</div>"
        '<aside class="card details" id="unit-details" aria-labelledby="unit-details-heading">'
        '<h2 id="unit-details-heading">Unit (FRAM function)</h2>'
        f'<p class="muted">Select a unit in {"the drawing or " if drawn else ""}the table.</p></aside></div>'
        + '<div class="sr-only" id="system-live" aria-live="polite" aria-atomic="true"></div>'
        + _json_script("unit-data", {"units": details, "states": list(STATES)})
        + ASSETS_DATA_SLOT
        + "</div>"
    )


def systems_missing_body() -> str:
    return not_found_body("This system")
