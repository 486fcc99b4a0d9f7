"""The mapping checked against the service (docs/bridge.md, *Checked at start-up*): every asset and
component the sources name exists for the key's tenant, and a load source's unit fits its geometry.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from app.bridge.lines import Path as KeyPath
from app.bridge.mapping_model import Mapping, Problem, in_order
from app.bridge.mapping_schema import GEOMETRY_LOADS, LOAD_UNITS

if TYPE_CHECKING:
    from app.client import ResonanceClient

# --- the service's side -----------------------------------------------------------------------------------

def check_against_service(mapping: Mapping, client: ResonanceClient) -> list[Problem]:
    """The problems of the mapping the service shows: an asset it does not hold, a component the
    asset does not have, a load unit its geometry does not take. Errors other than a 404 (the
    service unreachable, a refused key) are raised."""
    from app.client import ResonanceError

    problems: list[Problem] = []
    assets: dict[str, Any] = {}
    for source in mapping.sources:
        at: KeyPath = ("sources", source.index)
        if source.asset not in assets:
            try:
                assets[source.asset] = client.read_asset(source.asset)
            except ResonanceError as exc:
                if exc.status not in (404, 422):
                    raise
                assets[source.asset] = None
        asset = assets[source.asset]
        if asset is None:
            problems.append(mapping.where((*at, "asset"), f"the service at {mapping.service_url} holds no asset "
                                                           f"{source.asset!r} (for this key's tenant)"))
            continue
        by_id = {c.id: c for c in asset.components}
        for k, c in enumerate(source.components):
            component = by_id.get(c)
            where: KeyPath = (*at, "component") if source.capture is None else (*at, "components", k)
            if component is None:
                problems.append(mapping.where(where, f"asset {source.asset} ({asset.name}) has no component {c!r}; "
                                                     f"it has {', '.join(sorted(by_id))}"))
                continue
            if source.kind == "load":
                geometry = str((component.model.get("geometry") or {}).get("type", ""))
                takes = GEOMETRY_LOADS.get(geometry)
                if takes is not None and source.load_kind not in takes:
                    units = [u for u, k2 in LOAD_UNITS.items() if k2 in takes]
                    problems.append(mapping.where((*at, "unit"), f"component {c!r} has a {geometry!r} geometry, whose "
                                                                 f"load is {' or '.join(takes)} (unit "
                                                                 f"{' or '.join(units)}), not {source.unit}"))
    return in_order(problems)


def describe(problems: Iterable[Problem]) -> str:
    return "\n".join(str(p) for p in problems)
