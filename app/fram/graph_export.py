"""Export of the coupling network (``GET /v1/systems/{id}/graph``, SPEC §5).

Three formats: node-link JSON (the default, for web clients), GraphML (for
yEd, Gephi, networkx) and Graphviz DOT (for quick rendering). GraphML has no
list type, so edge ``labels`` and ``aspects`` are joined with ``"; "`` and
attributes that are ``None`` (no subsystem or component) are left out.
"""

from __future__ import annotations

from typing import Any

import networkx as nx

LIST_SEPARATOR = "; "


def graph_json(g: nx.DiGraph) -> dict[str, Any]:
    """Node-link JSON: ``{"nodes": [{id, name, subsystem, component}],
    "edges": [{source, target, weight, labels, aspects}]}``."""
    nodes = [
        {"id": n, "name": d.get("name"), "subsystem": d.get("subsystem"), "component": d.get("component")}
        for n, d in g.nodes(data=True)
    ]
    edges = [
        {
            "source": i,
            "target": j,
            "weight": float(d.get("weight", 1.0)),
            "labels": list(d.get("labels", [])),
            "aspects": list(d.get("aspects", [])),
        }
        for i, j, d in g.edges(data=True)
    ]
    return {"nodes": nodes, "edges": edges}


def graph_graphml(g: nx.DiGraph) -> str:
    """GraphML text via networkx; list attributes joined with ``"; "``, ``None`` attributes omitted."""
    h = nx.DiGraph()
    if g.graph.get("name"):
        h.graph["name"] = str(g.graph["name"])
    for n, d in g.nodes(data=True):
        h.add_node(n, **{k: str(v) for k, v in d.items() if v is not None})
    for i, j, d in g.edges(data=True):
        h.add_edge(
            i,
            j,
            weight=float(d.get("weight", 1.0)),
            labels=LIST_SEPARATOR.join(d.get("labels", [])),
            aspects=LIST_SEPARATOR.join(d.get("aspects", [])),
        )
    return "\n".join(nx.generate_graphml(h)) + "\n"


def dot_quote(s: object) -> str:
    """A DOT double-quoted string: backslash and quote escaped, line breaks as ``\\n``."""
    text = str(s).replace("\\", "\\\\").replace('"', '\\"')
    text = text.replace("\r\n", "\n").replace("\r", "\n").replace("\n", "\\n")
    return f'"{text}"'


def graph_dot(g: nx.DiGraph) -> str:
    """Graphviz DOT text; every id and attribute value is quoted and escaped.

    Nodes are labelled ``id: name``; edges by their shared labels and weight ``z``.
    """
    lines = [f"digraph {dot_quote(g.graph.get('name') or 'fram')} {{", "  rankdir=LR;", "  node [shape=hexagon];"]
    for n, d in g.nodes(data=True):
        attrs = {"label": f"{n}: {d.get('name') or n}"}
        for key in ("subsystem", "component"):
            if d.get(key) is not None:
                attrs[key] = str(d[key])
        lines.append(f"  {dot_quote(n)} [{_attrs(attrs)}];")
    for i, j, d in g.edges(data=True):
        w = float(d.get("weight", 1.0))
        labels = LIST_SEPARATOR.join(d.get("labels", []))
        attrs = {
            "label": f"{labels} (z={w:g})" if labels else f"z={w:g}",
            "z": f"{w:g}",
            "aspects": LIST_SEPARATOR.join(d.get("aspects", [])),
        }
        lines.append(f"  {dot_quote(i)} -> {dot_quote(j)} [{_attrs(attrs)}];")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _attrs(attrs: dict[str, str]) -> str:
    return ", ".join(f"{k}={dot_quote(v)}" for k, v in attrs.items())
