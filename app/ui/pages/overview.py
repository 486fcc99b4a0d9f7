"""The fleet overview (``/ui/``): the shell ui.js fills from the JSON API (docs/ui.md)."""

from __future__ import annotations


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
