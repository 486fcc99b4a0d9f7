"""The FRAM coupling network (SPEC §2.1).

Units become nodes. An output label of ``f_i`` that reappears (after
normalisation) as an input, precondition, resource, time or control label of
``f_j`` (``i ≠ j``) couples them: a directed edge ``f_i → f_j`` recording the
shared labels and the aspects of ``f_j`` they enter. The ``couplings`` list of a
definition then adds, removes or re-weights edges, in order. The edge weight
``z_ij`` — how likely a fault of ``f_i`` disturbs ``f_j`` — defaults to 1.0, or,
with an aspect weight table, to the largest weight among the aspects the edge
enters (aspects missing from the table weigh 1.0).
"""

from __future__ import annotations

import networkx as nx

from app.fram.definition import INCOMING_ASPECTS, SystemDefinition, UnitDefinition
from app.fram.errors import DefinitionError
from app.fram.labels import normalise_label

#: Weight of an aspect absent from the ``aspect_weights`` table, and of every edge without a table.
DEFAULT_EDGE_WEIGHT = 1.0


def _label_set(labels: list[str]) -> set[str]:
    """Normalised labels; labels that normalise to the empty string are ignored."""
    return {n for n in (normalise_label(s) for s in labels) if n}


def _aspect_weight(aspects: list[str], table: dict[str, float] | None) -> float:
    if not table or not aspects:
        return DEFAULT_EDGE_WEIGHT
    return max(float(table.get(a, DEFAULT_EDGE_WEIGHT)) for a in aspects)


def label_edges(units: list[UnitDefinition]) -> dict[tuple[str, str], dict[str, list[str]]]:
    """Edges implied by the labels alone: ``{(i, j): {"labels": [...], "aspects": [...]}}`` (SPEC §2.1)."""
    outputs = {u.id: _label_set(u.output) for u in units}
    incoming = {u.id: {a: _label_set(getattr(u, a)) for a in INCOMING_ASPECTS} for u in units}
    edges: dict[tuple[str, str], dict[str, list[str]]] = {}
    for src in units:
        out = outputs[src.id]
        if not out:
            continue
        for dst in units:
            if dst.id == src.id:
                continue
            shared: set[str] = set()
            aspects: list[str] = []
            for aspect, labels in incoming[dst.id].items():
                common = out & labels
                if common:
                    shared |= common
                    aspects.append(aspect)
            if shared:
                edges[(src.id, dst.id)] = {"labels": sorted(shared), "aspects": sorted(aspects)}
    return edges


def build_network(defn: SystemDefinition) -> nx.DiGraph:
    """Build the weighted coupling digraph of a definition (SPEC §2.1).

    Nodes are unit ids in definition order (attributes ``name``, ``subsystem``,
    ``component``); edges carry ``weight``, ``labels`` and ``aspects``. Overrides
    apply in order. Raises :class:`DefinitionError` (loc ``["couplings", k]``)
    for an override naming an unknown unit or removing an edge that does not exist.
    """
    g = nx.DiGraph(name=defn.name)
    for u in defn.units:
        g.add_node(u.id, name=u.name, subsystem=u.subsystem, component=u.component)
    table: dict[str, float] | None = ({a: w for a, w in defn.aspect_weights.items()} if defn.aspect_weights
                                      else None)
    for (i, j), attrs in label_edges(defn.units).items():
        g.add_edge(i, j, weight=_aspect_weight(attrs["aspects"], table), labels=attrs["labels"],
                   aspects=attrs["aspects"])

    errors: list[dict] = []
    for k, c in enumerate(defn.couplings):
        unknown = [uid for uid in (c.source, c.target) if uid not in g]
        if unknown:
            errors.append({"loc": ["couplings", k], "msg": f"coupling {k} names unknown unit {unknown[0]!r}"})
            continue
        if c.remove:
            if not g.has_edge(c.source, c.target):
                errors.append({
                    "loc": ["couplings", k],
                    "msg": f"coupling {k} removes {c.source} -> {c.target}, which does not exist",
                })
                continue
            g.remove_edge(c.source, c.target)
        elif g.has_edge(c.source, c.target):
            if c.weight is not None:
                g.edges[c.source, c.target]["weight"] = float(c.weight)
        else:
            weight = DEFAULT_EDGE_WEIGHT if c.weight is None else float(c.weight)
            g.add_edge(c.source, c.target, weight=weight, labels=[], aspects=[])
    if errors:
        raise DefinitionError(errors)
    return g


def validate_definition(defn: SystemDefinition) -> None:
    """Network-level checks of SPEC §2.1 (see :func:`build_network`); raises DefinitionError."""
    build_network(defn)
