"""Write FRAM Model Visualiser files (``.xfmv``): the inverse of :mod:`app.fram.xfmv`.

A stored definition and its network (SPEC §2.1) become an ``<FM>`` document FMV
opens: one ``<Function>`` per unit, every aspect label in its list (spelled like
the output it matches, since FMV joins names exactly), and one drawn
``<Aspect>`` connector per (output label, target aspect) a network edge uses.
The format's vocabulary shared with the reader (aspect lists and letters,
reserved metadata keys) is defined here, so the reader can re-export
:func:`write_xfmv` without an import cycle.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from typing import Any

import networkx as nx

from app.fram.definition import SystemDefinition
from app.fram.labels import normalise_label

#: (aspect, list element, item element, letter in ``<Aspect><Name>``); letter None for outputs.
ASPECT_LISTS: tuple[tuple[str, str, str, str | None], ...] = (
    ("input", "Inputs", "Input", "I"), ("output", "Outputs", "Output", None),
    ("precondition", "Preconditions", "Precondition", "P"), ("resource", "Resources", "Resource", "R"),
    ("time", "Times", "Time", "T"), ("control", "Controls", "Control", "C"),
)
LETTER_ASPECT = {letter: aspect for aspect, _, _, letter in ASPECT_LISTS if letter}
ASPECT_LETTER = {aspect: letter for letter, aspect in LETTER_ASPECT.items()}
#: Reserved ``<metadata>`` children written on export and mapped back to unit fields on import.
RESERVED = {"resonance_unit_id": "id", "resonance_subsystem": "subsystem", "resonance_component": "component"}
_XML_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.-]*$")
# Offsets of each aspect's connector on a function hexagon drawn at (x, y), read off FMV files.
_ANCHOR = {"output": (93.5, 50.0), "input": (6.0, 50.0), "time": (28.0, 12.0), "control": (71.5, 12.0),
           "precondition": (28.0, 88.0), "resource": (71.5, 88.0)}


def _metadata_element(parent: ET.Element, metadata: dict[str, str]) -> None:
    """Inverse of the reader's metadata flattening; keys that are not XML paths go to ``<resonance_meta name=...>``."""
    md = ET.SubElement(parent, "metadata")
    made: dict[str, ET.Element] = {}
    for key, value in metadata.items():
        path, _, attr = key.partition("@")
        steps = path.split("/")
        if not all(_XML_NAME.match(s) for s in steps) or (attr and not _XML_NAME.match(attr)):
            ET.SubElement(md, "resonance_meta", name=key).text = value
            continue
        el, walked = md, ""
        for s in steps:
            walked = f"{walked}/{s}" if walked else s
            if walked not in made:
                made[walked] = ET.SubElement(el, s)
            el = made[walked]
        if attr:
            el.set(attr, value)
        else:
            el.text = value


def _id_numbers(ids: list[str]) -> dict[str, int]:
    nums = [int(i[1:]) if re.fullmatch(r"f\d+", i) else None for i in ids]
    if None not in nums and len(set(nums)) == len(nums):
        return dict(zip(ids, nums, strict=True))  # type: ignore[arg-type]
    return {uid: k for k, uid in enumerate(ids)}


def _position(unit: Any, k: int, cols: int) -> tuple[str, str]:
    """The stored drawing position (metadata ``fram:x``/``fram:y``) or the k-th cell of a grid."""
    md = unit.metadata or {}
    try:
        if math.isfinite(float(md["fram:x"])) and math.isfinite(float(md["fram:y"])):
            return md["fram:x"], md["fram:y"]
    except (KeyError, ValueError):
        pass
    return repr(40.0 + 250.0 * (k % cols)), repr(40.0 + 180.0 * (k // cols))


def _curve(start: tuple[float, float], end: tuple[float, float]) -> tuple[str, str]:
    """FMV's two-quadratic connector from output ``start`` to aspect ``end`` (``<Curve>``, ``<Curve2>``)."""
    (sx, sy), (ex, ey) = start, end
    c1, c2, mid = (ex + (sx - ex) / 4, ey), (sx + (ex - sx) / 4, sy), ((sx + ex) / 2, (sy + ey) / 2)
    curve = "|".join(f"{v:.2f}" for p in (start, end, c1, c2, mid) for v in p)
    q = " ".join(f"{v:.2f}" for v in (*c1, *mid))
    r = " ".join(f"{v:.2f}" for v in (*c2, sx, sy))
    return curve, f"M {ex:.2f} {ey:.2f} Q {q} Q {r}"


def _write_function(parent: ET.Element, u: Any, nr: int, spot: tuple[str, str]) -> None:
    md = dict(u.metadata or {})
    has_incoming = any(getattr(u, a) for a in LETTER_ASPECT.values())
    attrs = {"fnStyle": "1", "Tp": "-1", "Pp": "-1", "x": spot[0], "y": spot[1],
             **{f"profile{c}": "All" for c in "IPRCT"}, "orphans": "0", "profileFn": "",
             "isInput": "true" if has_incoming else "false", "Kt": "", "Kp": ""}
    attrs.update({a: md[f"fram:{a}"] for a in ("style", "color", "fnType") if f"fram:{a}" in md})
    fn = ET.SubElement(parent, "Function", attrs)
    ET.SubElement(fn, "IDNr").text = str(nr)
    ET.SubElement(fn, "FunctionType").text = "2" if md.get("fram:function_type") == "background" else "0"
    ET.SubElement(fn, "IDName").text = u.name
    if u.description:
        ET.SubElement(fn, "Description").text = u.description
    md = {k: v for k, v in md.items() if not k.startswith("fram:")}
    if u.id != f"f{nr}":
        md["resonance_unit_id"] = u.id
    md.update({key: getattr(u, f) for key, f in RESERVED.items() if f != "id" and getattr(u, f)})
    if md:
        _metadata_element(fn, md)


def _connectors(src: Any, dst: Any, data: dict, spelling: dict[str, str],
                normalised: dict[str, dict[str, set[str]]]) -> list[tuple[str, str]]:
    """(label, target aspect) of each FMV connector drawing one network edge; ``normalised`` holds
    each unit's normalised labels by aspect (computed once, not once per edge)."""
    shared = set(data.get("labels") or []) & normalised[src.id]["output"]
    found = {(spelling.get(n, n), a) for a in (data.get("aspects") or [])
             for n in normalised[dst.id][a] & shared}
    return sorted(found) or [(f"{src.name} -> {dst.name}", "input")]


def write_xfmv(defn: SystemDefinition | dict, graph: nx.DiGraph) -> bytes:
    """Write a definition and its network as an ``.xfmv`` file FMV opens (inverse of :func:`parse_xfmv`).

    Functions keep their stored position (metadata ``fram:x``/``fram:y``) or go on
    a grid; every aspect label goes to its list, spelled like the output it
    matches so FMV joins them by name; every network edge becomes one
    ``<Aspect>`` per (output label, target aspect) it uses, or one ``I``
    connector when the edge has no labels (an override-added edge).
    """
    if isinstance(defn, dict):
        defn = SystemDefinition.model_validate(defn)
    if not isinstance(graph, nx.DiGraph):
        raise TypeError(f"graph must be a networkx.DiGraph, got {type(graph).__name__}")
    units = {u.id: u for u in defn.units}
    stray = [str(n) for n in graph.nodes if n not in units]
    if stray:
        raise ValueError(f"graph nodes not in the definition: {', '.join(stray)}")
    nr = _id_numbers(list(units))
    spelling: dict[str, str] = {}
    for u in defn.units:
        for s in u.output:
            spelling.setdefault(normalise_label(s), s)
    root = ET.Element("FM", Version="0,0,2,0")
    functions = ET.SubElement(root, "Functions")
    cols = max(1, math.ceil(math.sqrt(len(units))))
    spots = {u.id: _position(u, k, cols) for k, u in enumerate(defn.units)}
    for u in defn.units:
        _write_function(functions, u, nr[u.id], spots[u.id])
    aspects = ET.SubElement(root, "Aspects", Enhanced="true", scaleFunction="1", scaleAspect="1",
                            scaleZoom="1", WebEnhanced="notupdated")
    normalised = {u.id: {a: {normalise_label(s) for s in getattr(u, a)} for a, *_ in ASPECT_LISTS}
                  for u in defn.units}
    for src, dst, data in graph.edges(data=True):
        (sx, sy), (ex, ey) = (tuple(map(float, spots[src])), tuple(map(float, spots[dst])))
        for label, aspect in _connectors(units[src], units[dst], data, spelling, normalised):
            el = ET.SubElement(aspects, "Aspect", x="0", y="0", directionX="from", directionY="to",
                               notGroup="true", outputFn=str(nr[src]), toFn=str(nr[dst]))
            ET.SubElement(el, "Name").text = f"{nr[src]}|{label}|{nr[dst]}|{ASPECT_LETTER[aspect]}"
            start = (sx + _ANCHOR["output"][0], sy + _ANCHOR["output"][1])
            curve, path = _curve(start, (ex + _ANCHOR[aspect][0], ey + _ANCHOR[aspect][1]))
            ET.SubElement(el, "Curve").text = curve
            ET.SubElement(el, "Curve2").text = path
    for aspect, plural, singular, _ in sorted(ASPECT_LISTS, key=lambda t: t[1]):
        lst = ET.SubElement(root, plural)
        items = [(u, label) for u in defn.units for label in getattr(u, aspect)]
        for k, (u, label) in enumerate(items):
            item = ET.SubElement(lst, singular, orphan="false")
            ET.SubElement(item, "IDNr").text = str(k)
            ET.SubElement(item, "IDName").text = spelling.get(normalise_label(label), label)
            ET.SubElement(item, "FunctionIDNr").text = str(nr[u.id])
    ET.indent(root, space="  ")
    declaration = b'<?xml version="1.0" encoding="UTF-8" standalone="yes"?>\n'
    return declaration + ET.tostring(root, encoding="utf-8", xml_declaration=False) + b"\n"
