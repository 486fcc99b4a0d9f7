"""The alerts page (``/ui/alerts``): open alerts, the rule form and rules, the event feed and the
webhook deliveries (docs/alerts.md)."""

from __future__ import annotations

from html import escape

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
