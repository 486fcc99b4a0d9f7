"""A fleet's page (``/ui/fleets/{name}``): the shell fleets.js fills with the fleet's fit."""

from __future__ import annotations

from html import escape


def fleet_fit_body(name: str) -> str:
    """The fleet page's shell, naming the fleet whose fit fleets.js reads."""
    return f'<div id="fleet" data-fleet="{escape(name)}"><p class="muted">Loading the fleet…</p></div>'
