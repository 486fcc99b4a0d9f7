"""What changed between two revisions of a system (SPEC §8.1).

Pure domain code: from two definitions, their coupling bodies (:func:`app.fram.analysis.analyse`)
and their node-link graphs (:func:`app.fram.graph_export.graph_json`), :func:`revision_changes`
says which units were added, removed or edited (and which fields of an edited unit), which
couplings were added, removed or changed, and per unit the coupling loss (SPEC §2.3), its
relative disturbance ``CL_i / max_k CL_k`` (SPEC §2.4) and its particle share of a reference
budget before and after.

The reference budget is :data:`REFERENCE_PARTICLES_PER_UNIT` particles per unit of the
revision, split over *all* its units by :func:`app.fram.allocation.allocate_particles`; it shows
how the revision moves particles between units. What a bound component really gets depends on
its asset's budget and monitored units, which this module does not know.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

from app.fram.allocation import allocate_particles, disturbance_scales
from app.fram.definition import SystemDefinition
from app.fram.graph_export import graph_json
from app.fram.network import build_network

#: Particles per unit of the reference budget of the per-unit ``allocation`` (5000 × units).
REFERENCE_PARTICLES_PER_UNIT = 5000
#: Relative tolerance under which two computed indices are the same value (summation-order noise).
SAME_VALUE_RTOL = 1e-12
#: The per-unit quantities a unit's ``changed`` list can name.
UNIT_QUANTITIES = ("coupling_loss", "relative_disturbance", "allocation")


class RevisionState(NamedTuple):
    """One revision as the diff reads it: its definition, its coupling body and its graph JSON
    (rebuilt from the definition when None)."""

    definition: SystemDefinition
    coupling: Mapping[str, Any]
    graph: Mapping[str, Any] | None = None


def coupling_losses(coupling: Mapping[str, Any]) -> dict[str, float]:
    """``{unit id: CL_i}`` of a coupling body, in its unit order."""
    return {str(u["id"]): float(u["coupling_loss"]) for u in coupling["units"]}


def reference_allocation(coupling: Mapping[str, Any]) -> dict[str, int]:
    """The particle share of every unit when ``5000 × n`` particles are split over all ``n`` units
    by coupling loss (SPEC §2.4)."""
    losses = coupling_losses(coupling)
    units = list(losses)
    return allocate_particles(REFERENCE_PARTICLES_PER_UNIT * len(units), units, losses)


def relative_disturbances(coupling: Mapping[str, Any]) -> dict[str, float]:
    """``CL_i / max_k CL_k`` over the revision's units (all 0 when every CL is 0; SPEC §2.4)."""
    losses = coupling_losses(coupling)
    return disturbance_scales(1.0, list(losses), losses)


def _graph(state: RevisionState) -> Mapping[str, Any]:
    return state.graph if state.graph is not None else graph_json(build_network(state.definition))


def _units(defn: SystemDefinition) -> dict[str, dict[str, Any]]:
    return {u.id: u.model_dump(mode="json", by_alias=True) for u in defn.units}


def _edited_fields(before: Mapping[str, Any], after: Mapping[str, Any]) -> list[str]:
    keys = [*after, *(k for k in before if k not in after)]
    return [k for k in keys if before.get(k) != after.get(k)]


def unit_changes(before: SystemDefinition, after: SystemDefinition) -> dict[str, Any]:
    """``{added, removed, edited, edited_fields}``: ids in definition order (removed ones in the
    earlier revision's order), and per edited unit the fields of its definition that differ."""
    old, new = _units(before), _units(after)
    edited_fields = {uid: fields for uid, unit in new.items()
                     if uid in old and (fields := _edited_fields(old[uid], unit))}
    return {
        "added": [uid for uid in new if uid not in old],
        "removed": [uid for uid in old if uid not in new],
        "edited": list(edited_fields),
        "edited_fields": edited_fields,
    }


def _edge(e: Mapping[str, Any]) -> dict[str, Any]:
    return {"source": str(e["source"]), "target": str(e["target"]), "weight": float(e.get("weight", 1.0)),
            "labels": list(e.get("labels", [])), "aspects": list(e.get("aspects", []))}


def coupling_changes(before_graph: Mapping[str, Any], after_graph: Mapping[str, Any]) -> dict[str, Any]:
    """``{added, removed, changed}`` couplings (edges ``source → target`` as the graph JSON
    describes them: weight, shared labels, aspects of the target they enter). ``changed`` holds
    the edges present in both revisions whose weight, labels or aspects differ, as
    ``{source, target, before, after}``."""
    old = {(e["source"], e["target"]): _edge(e) for e in before_graph["edges"]}
    new = {(e["source"], e["target"]): _edge(e) for e in after_graph["edges"]}
    return {
        "added": [e for key, e in new.items() if key not in old],
        "removed": [e for key, e in old.items() if key not in new],
        "changed": [{"source": key[0], "target": key[1], "before": old[key], "after": e}
                    for key, e in new.items() if key in old and old[key] != e],
    }


def _same(a: float | None, b: float | None) -> bool:
    if a is None or b is None:
        return a is b
    return math.isclose(a, b, rel_tol=SAME_VALUE_RTOL, abs_tol=1e-300)


def per_unit_changes(before: RevisionState, after: RevisionState, units: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per unit of either revision (the later's order, then the removed ones): its status and
    ``coupling_loss``, ``relative_disturbance`` and ``allocation`` as ``{before, after}`` (None
    where the unit is absent), and ``changed``, the quantities that differ."""
    values: dict[str, tuple[Mapping[str, float], Mapping[str, float]]] = {
        "coupling_loss": (coupling_losses(before.coupling), coupling_losses(after.coupling)),
        "relative_disturbance": (relative_disturbances(before.coupling), relative_disturbances(after.coupling)),
        "allocation": (reference_allocation(before.coupling), reference_allocation(after.coupling)),
    }
    ids = [u.id for u in after.definition.units] + list(units["removed"])
    added, removed, edited = set(units["added"]), set(units["removed"]), set(units["edited"])
    out = []
    for uid in ids:
        status = ("added" if uid in added else "removed" if uid in removed
                  else "edited" if uid in edited else "unchanged")
        entry: dict[str, Any] = {"id": uid, "status": status}
        changed = []
        for quantity, (old, new) in values.items():
            pair = {"before": old.get(uid), "after": new.get(uid)}
            entry[quantity] = pair
            if not _same(pair["before"], pair["after"]):
                changed.append(quantity)
        entry["changed"] = changed
        out.append(entry)
    return out


def system_field_changes(before: SystemDefinition, after: SystemDefinition) -> list[str]:
    """The definition's fields other than ``units`` that differ (name, couplings, ahp, ...)."""
    old = before.model_dump(mode="json", by_alias=True, exclude={"units"})
    new = after.model_dump(mode="json", by_alias=True, exclude={"units"})
    return _edited_fields(old, new)


def _count(n: int, noun: str, verb: str) -> str:
    return f"{n} {noun}{'' if n == 1 else 's'} {verb}"


def summary_line(units: Mapping[str, Sequence[Any]], couplings: Mapping[str, Sequence[Any]],
                 system_fields: Sequence[str]) -> str:
    """One line such as ``"2 units edited, 1 coupling removed"`` (``"no change"`` when nothing differs)."""
    parts = [_count(len(units[k]), "unit", k) for k in ("added", "removed", "edited") if units[k]]
    parts += [_count(len(couplings[k]), "coupling", k) for k in ("added", "removed", "changed") if couplings[k]]
    if system_fields:
        parts.append(f"{', '.join(system_fields)} changed")
    return ", ".join(parts) or "no change"


def revision_changes(before: RevisionState, after: RevisionState) -> dict[str, Any]:
    """The changes from ``before`` to ``after`` (SPEC §8.1), as JSON-ready values:
    ``{summary, units, couplings, per_unit, system_fields, reference_particles_per_unit}``."""
    units = unit_changes(before.definition, after.definition)
    couplings = coupling_changes(_graph(before), _graph(after))
    fields = system_field_changes(before.definition, after.definition)
    return {
        "summary": summary_line(units, couplings, fields),
        "units": units,
        "couplings": couplings,
        "system_fields": fields,
        "per_unit": per_unit_changes(before, after, units),
        "reference_particles_per_unit": REFERENCE_PARTICLES_PER_UNIT,
    }
