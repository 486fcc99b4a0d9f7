"""The assets bound to a system's units, on its page: a badge on each hexagon and a list for the
unit details, put in at every request (docs/ui.md, "Bound assets")."""

from __future__ import annotations

from html import escape
from typing import Any
from urllib.parse import quote

from app.ui.fram_svg import ASSETS_SLOT
from app.ui.pages.shell import cycles_text, json_script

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
            + (f", RUL 5 % {cycles_text(rul)} cycles" if rul is not None else ", RUL 5 % beyond reach"))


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
    return content.replace(ASSETS_DATA_SLOT, json_script("bound-assets", data), 1)
