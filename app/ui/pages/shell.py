"""The document around every dashboard page, and what every page writes alike.

The pages are small shells plus server-rendered content where the server can know the
caller's tenant (open mode, or a request that carries a key, such as the fragments the
pages fetch). Data that changes (the fleet's risks, an asset's plots) is fetched by
``/ui/static/ui.js`` from the JSON API with the caller's key. Every inserted value is escaped.
"""

from __future__ import annotations

import json
from html import escape
from typing import Any

from app import __version__

STATIC = f"/ui/static/{{}}?v={__version__}"


def json_script(element_id: str, data: Any) -> str:
    """``data`` as a JSON ``<script>`` of id ``element_id`` that no ``<`` or ``>`` in it can close."""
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
    """A 404 page's body: ``what`` does not exist for the caller's tenant (another's is not told apart)."""
    return (f'<h1 data-not-found="1">Not found</h1><p class="lead">{escape(what)} does not exist, or '
            'belongs to another tenant.</p><p><a href="/ui/">Back to the fleet</a></p>')


def loading_body(fragment: str | None = None) -> str:
    """A page's placeholder, naming the ``fragment`` ui.js fetches with the caller's key."""
    attr = f' data-fragment="{escape(fragment)}"' if fragment else ""
    return f'<div id="content"{attr}><p class="muted">Loading…</p></div>'


def cycles_text(v: float) -> str:
    """A count of cycles as every page writes it: whole, or one decimal, thousands grouped."""
    v = float(v)
    return f"{int(v):,}" if v.is_integer() else f"{v:,.1f}"


def json_data(attr: str, key: str, data: Any) -> str:
    """``data`` as a JSON ``<script>`` keyed by the attribute ``attr`` = ``key`` (one per component)."""
    text = json.dumps(data, separators=(",", ":")).replace("<", "\\u003c").replace(">", "\\u003e")
    return f'<script type="application/json" {attr}="{escape(key)}">{text}</script>'
