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
from app.fram.errors import DefinitionError, NetworkTooLarge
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


def label_edges(units: list[UnitDefinition], *, max_couplings: int | None = None,
                max_shared_labels: int | None = None) -> dict[tuple[str, str], dict[str, list[str]]]:
    """Edges implied by the labels alone: ``{(i, j): {"labels": [...], "aspects": [...]}}`` (SPEC §2.1),
    in definition order of ``i`` then ``j``.

    Each label is looked up in an index of the aspects it enters, so the work grows with the
    couplings found, not with the square of the units. With ``max_couplings`` (or
    ``max_shared_labels``, the labels summed over the edges) the search stops, with a
    :class:`NetworkTooLarge`, as soon as the labels imply more.
    """
    order = {u.id: k for k, u in enumerate(units)}
    entering: dict[str, list[tuple[str, str]]] = {}  # label -> (unit id, aspect) it enters
    for u in units:
        for aspect in INCOMING_ASPECTS:
            for label in _label_set(getattr(u, aspect)):
                entering.setdefault(label, []).append((u.id, aspect))
    edges: dict[tuple[str, str], dict[str, list[str]]] = {}
    shared_total = 0
    for src in units:
        found: dict[str, tuple[set[str], set[str]]] = {}
        for label in _label_set(src.output):
            for dst, aspect in entering.get(label, ()):
                if dst == src.id:
                    continue
                labels, aspects = found.setdefault(dst, (set(), set()))
                if label not in labels:
                    labels.add(label)
                    shared_total += 1
                aspects.add(aspect)
            if max_couplings is not None and len(edges) + len(found) > max_couplings:
                raise NetworkTooLarge(["units"], f"the units' aspect labels couple more than {max_couplings:,} pairs "
                                      f"of units; the limit is {max_couplings:,} couplings per system", "couplings")
            if max_shared_labels is not None and shared_total > max_shared_labels:
                raise NetworkTooLarge(["units"], f"the couplings would share more than {max_shared_labels:,} labels "
                                      f"in all; the limit is {max_shared_labels:,}", "shared_labels")
        for dst in sorted(found, key=order.__getitem__):
            labels, aspects = found[dst]
            edges[(src.id, dst)] = {"labels": sorted(labels), "aspects": sorted(aspects)}
    return edges


def build_network(defn: SystemDefinition, *, max_units: int | None = None, max_couplings: int | None = None,
                  max_shared_labels: int | None = None) -> nx.DiGraph:
    """Build the weighted coupling digraph of a definition (SPEC §2.1).

    Nodes are unit ids in definition order (attributes ``name``, ``subsystem``,
    ``component``); edges carry ``weight``, ``labels`` and ``aspects``. Overrides
    apply in order. Raises :class:`DefinitionError` (loc ``["couplings", k]``)
    for an override naming an unknown unit or removing an edge that does not exist,
    and :class:`NetworkTooLarge`, before any work, for more than ``max_units`` units, and
    when the network would have more than ``max_couplings`` edges or ``max_shared_labels``
    labels on them (:func:`label_edges`).
    """
    if max_units is not None and len(defn.units) > max_units:
        raise NetworkTooLarge(["units"], f"{len(defn.units):,} units exceed the limit of {max_units:,} per system",
                              "units")
    g = nx.DiGraph(name=defn.name)
    for u in defn.units:
        g.add_node(u.id, name=u.name, subsystem=u.subsystem, component=u.component)
    table: dict[str, float] | None = ({a: w for a, w in defn.aspect_weights.items()} if defn.aspect_weights
                                      else None)
    implied = label_edges(defn.units, max_couplings=max_couplings, max_shared_labels=max_shared_labels)
    for (i, j), attrs in implied.items():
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
    if max_couplings is not None and g.number_of_edges() > max_couplings:
        raise NetworkTooLarge(["couplings"], f"the couplings overrides bring the network to {g.number_of_edges():,} "
                              f"couplings; the limit is {max_couplings:,} per system", "couplings")
    return g


def validate_definition(defn: SystemDefinition) -> None:
    """Network-level checks of SPEC §2.1 (see :func:`build_network`); raises DefinitionError."""
    build_network(defn)
