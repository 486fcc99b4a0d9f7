"""Read and write FRAM Model Visualiser files (``.xfmv``), the usual exchange format for FRAM models.

An ``.xfmv`` file is XML with root ``<FM>``: ``<Functions>`` lists the functions
(``IDNr``, ``IDName``, ``FunctionType`` 0 foreground / 2 background, optional
``Description`` and ``<metadata>``, drawing position in the ``x``/``y``
attributes); six lists beside it (``Inputs/Input``, ``Outputs/Output``,
``Preconditions/Precondition``, ``Resources/Resource``, ``Times/Time``,
``Controls/Control``) hold the aspects, each an ``IDName`` attached to its
function by ``FunctionIDNr``; ``<Aspects>`` holds the drawn couplings, one
``<Aspect>`` per (output function, aspect name, target function, target aspect
letter) in ``<Name>out|name|to|X</Name>``. FMV couples aspects with equal names,
which is the SPEC §2.1 edge rule, so a function becomes a unit ``f<IDNr>`` and
its aspects become label lists. Drawn couplings the names do not imply become
``couplings`` overrides, so the network shows what the file draws. Parsing goes
through defusedxml: DOCTYPEs, entity declarations and external references are refused.
Writing lives in :mod:`app.fram.xfmv_write`; :func:`write_xfmv` is re-exported here.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any
from xml.parsers.expat import ErrorString

from defusedxml import DefusedXmlException
from defusedxml.ElementTree import ParseError, fromstring

from app.fram.definition import SystemDefinition
from app.fram.errors import DefinitionError, NetworkTooLarge
from app.fram.labels import normalise_label
from app.fram.xfmv_write import ASPECT_LISTS, LETTER_ASPECT, RESERVED, write_xfmv

MAX_XFMV_BYTES = 5 * 1024 * 1024
DEFAULT_NAME = "Imported FRAM model"
#: Function attributes kept in unit metadata as ``fram:<attr>`` (layout and colour survive a round trip).
KEPT_ATTRIBUTES = ("x", "y", "style", "color", "fnType")
FUNCTION_TYPE = {"0": "foreground", "2": "background"}
OPTION_KEYS = {"name", "description", "variability", "ahp", "aspect_weights", "allow_inconsistent",
               "centrality", "components", "couplings"}
__all__ = ["ASPECT_LISTS", "DEFAULT_NAME", "MAX_XFMV_BYTES", "load_xfmv", "parse_xfmv", "write_xfmv"]


def _fail(loc: list[Any], msg: str) -> DefinitionError:
    return DefinitionError([{"loc": loc, "msg": msg}])


def _text(el: ET.Element | None, child: str) -> str:
    found = el.find(child) if el is not None else None
    return (found.text or "").strip() if found is not None else ""


def _read_root(data: bytes) -> ET.Element:
    """Parse safely (SPEC §5 hardening); every failure is a DefinitionError naming what is wrong.

    FMV never writes a DOCTYPE, so any DTD is refused outright (this also stops
    entity expansion and external entities before they are declared).
    """
    if not isinstance(data, (bytes, bytearray)):
        raise TypeError(f"xfmv data must be bytes, got {type(data).__name__}")
    if len(data) > MAX_XFMV_BYTES:
        raise _fail(["xfmv"], f"file is {len(data)} bytes; the limit is {MAX_XFMV_BYTES} bytes")
    try:
        root = fromstring(bytes(data), forbid_dtd=True, forbid_entities=True, forbid_external=True)
    except DefusedXmlException as exc:
        raise _fail(["xfmv"], "document type declarations (DOCTYPE), entities and external references are refused "
                    "in .xfmv files "
                    f"({type(exc).__name__}: {exc})") from None
    except ParseError as exc:
        line, col = exc.position
        raise _fail(["xfmv"], f"malformed XML at line {line}, column {col + 1}: {ErrorString(exc.code)}") from None
    if root.tag != "FM":
        raise _fail(["xfmv"], f"root element is <{root.tag}>, expected <FM> (FRAM Model Visualiser file)")
    return root


def _flatten_metadata(md: ET.Element) -> dict[str, str]:
    """``<metadata>`` children as dict[str, str]: ``tag`` → text, ``tag@attr`` → attribute, ``a/b`` → nested."""
    out: dict[str, str] = {}

    def put(key: str, value: str) -> None:
        k, n = key, 1
        while k in out:
            n += 1
            k = f"{key}[{n}]"
        out[k] = value

    def walk(el: ET.Element, prefix: str) -> None:
        key = el.get("name", "") if el.tag == "resonance_meta" else prefix + el.tag
        if len(el) == 0 or el.text and el.text.strip():
            put(key, (el.text or "").strip())
        for attr, value in el.attrib.items():
            if el.tag != "resonance_meta":
                put(f"{key}@{attr}", value)
        for child in el:
            walk(child, key + "/")

    for child in md:
        walk(child, "")
    return out


def _functions(root: ET.Element, notes: list[str],
               max_functions: int | None = None) -> tuple[list[dict[str, Any]], dict[str, str]]:
    units: list[dict[str, Any]] = []
    by_nr: dict[str, str] = {}
    unnamed, background = [], []
    functions = root.findall("Functions/Function")
    if max_functions is not None and len(functions) > max_functions:
        raise NetworkTooLarge(["xfmv", "Functions"], f"the file has {len(functions):,} functions, more than the "
                              f"{max_functions:,} units a system may have (each function becomes a unit)", "units")
    for k, fn in enumerate(functions):
        nr = _text(fn, "IDNr")
        if not nr:
            raise _fail(["xfmv", "Functions", k, "IDNr"], f"function {k} has no IDNr")
        if nr in by_nr:
            raise _fail(["xfmv", "Functions", k, "IDNr"], f"function IDNr {nr} appears twice")
        meta = fn.find("metadata")
        md = _flatten_metadata(meta) if meta is not None else {}
        unit: dict[str, Any] = {"id": md.pop("resonance_unit_id", "") or f"f{nr}"}
        for key, field in RESERVED.items():
            if key in md and field != "id":
                unit[field] = md.pop(key)
        name = _text(fn, "IDName")
        if not name:
            unnamed.append(unit["id"])
        unit["name"] = name or f"Function {nr}"
        ftype = _text(fn, "FunctionType")
        md["fram:function_type"] = FUNCTION_TYPE.get(ftype, ftype or "foreground")
        if md["fram:function_type"] == "background":
            background.append(unit["id"])
        md.update({f"fram:{a}": fn.get(a, "") for a in KEPT_ATTRIBUTES if fn.get(a) is not None})
        if _text(fn, "Description"):
            unit["description"] = _text(fn, "Description")
        unit["metadata"] = md
        unit.update({aspect: [] for aspect, *_ in ASPECT_LISTS})
        by_nr[nr] = unit["id"]
        units.append(unit)
    if not units:
        raise _fail(["xfmv", "Functions"], "the file defines no <Functions><Function>")
    if unnamed:
        notes.append(f"functions without IDName are named 'Function <IDNr>': {', '.join(unnamed)}")
    if background:
        notes.append("background functions (FunctionType 2) are kept as units with metadata "
                     f"fram:function_type=background: {', '.join(background)}")
    return units, by_nr


def _aspects(root: ET.Element, units: list[dict[str, Any]], by_nr: dict[str, str], notes: list[str]) -> None:
    index = {u["id"]: u for u in units}
    dropped: list[str] = []
    for aspect, plural, singular, _ in ASPECT_LISTS:
        seen: dict[str, set[str]] = {}  # unit id -> normalised labels of this aspect so far
        for item in root.findall(f"{plural}/{singular}"):
            label, nr = _text(item, "IDName"), _text(item, "FunctionIDNr")
            if not label or nr not in by_nr:
                why = "no IDName" if not label else f"unknown function {nr!r}"
                dropped.append(f"{singular} {_text(item, 'IDNr') or '?'} ({why})")
                continue
            known = seen.setdefault(by_nr[nr], set())
            if normalise_label(label) not in known:
                known.add(normalise_label(label))
                index[by_nr[nr]][aspect].append(label)
    if dropped:
        notes.append(f"aspects dropped: {'; '.join(dropped)}")


def _drawn(root: ET.Element, by_nr: dict[str, str], notes: list[str]) -> set[tuple[str, str, str, str]]:
    """Drawn couplings as (source id, target id, aspect, normalised label)."""
    drawn: set[tuple[str, str, str, str]] = set()
    bad: list[str] = []
    for el in root.findall("Aspects/Aspect"):
        name = _text(el, "Name")
        parts = name.split("|")
        if len(parts) < 4 or parts[0] not in by_nr or parts[-2] not in by_nr or parts[-1] not in LETTER_ASPECT:
            bad.append(repr(name))
            continue
        label = normalise_label("|".join(parts[1:-2]))
        drawn.add((by_nr[parts[0]], by_nr[parts[-2]], LETTER_ASPECT[parts[-1]], label))
    if bad:
        notes.append(f"drawn <Aspect> entries not understood and ignored: {', '.join(bad)}")
    return drawn


def _implied(units: list[dict[str, Any]], max_couplings: int | None = None) -> set[tuple[str, str, str, str]]:
    """Name-matched couplings (SPEC §2.1) as (source id, target id, aspect, normalised label).

    Labels are looked up in an index of the aspects they enter (work in proportion to the
    matches); past ``max_couplings`` pairs of functions, :class:`NetworkTooLarge`.
    """
    entering: dict[str, set[tuple[str, str]]] = {}
    for dst in units:
        for aspect, _, _, letter in ASPECT_LISTS:
            if letter:
                for s in dst[aspect]:
                    entering.setdefault(normalise_label(s), set()).add((dst["id"], aspect))
    found: set[tuple[str, str, str, str]] = set()
    pairs: set[tuple[str, str]] = set()
    for src in units:
        for n in {normalise_label(s) for s in src["output"]}:
            for target, aspect in entering.get(n, ()):
                if target != src["id"]:
                    found.add((src["id"], target, aspect, n))
                    pairs.add((src["id"], target))
            if max_couplings is not None and len(pairs) > max_couplings:
                raise NetworkTooLarge(["xfmv"], f"the functions' aspect names couple more than {max_couplings:,} "
                                      f"pairs of functions; the limit is {max_couplings:,} couplings per system",
                                      "couplings")
    return found


def _couplings(root: ET.Element, units: list[dict[str, Any]], by_nr: dict[str, str], notes: list[str],
               max_couplings: int | None = None) -> list[dict]:
    drawn, implied = _drawn(root, by_nr, notes), _implied(units, max_couplings)
    drawn_pairs, implied_pairs = {q[:2] for q in drawn}, {q[:2] for q in implied}
    overrides: list[dict[str, Any]] = [{"source": s, "target": t} for s, t in sorted(drawn_pairs - implied_pairs)]
    if overrides:
        notes.append("drawn couplings not implied by equal aspect names are added as couplings overrides "
                     f"(weight 1.0, no labels): {', '.join(o['source'] + '->' + o['target'] for o in overrides)}")
    if root.find("Aspects") is None:
        if implied:
            notes.append("no <Aspects> element: the couplings are those implied by equal aspect names")
        return overrides
    removed = sorted(implied_pairs - drawn_pairs)
    if removed:
        notes.append("couplings implied by equal names (after trimming and case-folding) but not drawn in the file "
                     f"are removed by couplings overrides: {', '.join(f'{s}->{t}' for s, t in removed)}")
    overrides += [{"source": s, "target": t, "remove": True} for s, t in removed]
    extra = sorted(f"{s}->{t} {a} {lab!r}" for s, t, a, lab in implied - drawn if (s, t) in drawn_pairs)
    if extra:
        notes.append(f"aspects matched by name but not drawn, kept on drawn edges: {', '.join(extra)}")
    return overrides


def _apply_options(defn: dict[str, Any], options: dict[str, Any], notes: list[str]) -> None:
    if not isinstance(options, dict):
        raise _fail(["options"], f"options must be a JSON object, got {type(options).__name__}")
    unknown = sorted(set(options) - OPTION_KEYS)
    if unknown:
        allowed = ", ".join(sorted(OPTION_KEYS))
        raise _fail(["options", unknown[0]], f"unknown option {unknown[0]!r}; allowed: {allowed}")
    index = {u["id"]: u for u in defn["units"]}
    for key in ("variability", "components"):
        table = options.get(key) or {}
        if not isinstance(table, dict):
            raise _fail(["options", key], f"{key} must map unit id to an object")
        for uid, value in table.items():
            if uid not in index:
                raise _fail(["options", key, uid], f"{key} names unknown unit {uid!r}; units are {', '.join(index)}")
            if key == "variability":
                index[uid]["variability"] = value
                continue
            if not isinstance(value, dict) or set(value) - {"component", "subsystem"}:
                raise _fail(["options", key, uid], "components entries take only 'component' and 'subsystem'")
            index[uid].update(value)
    for key in ("name", "description", "ahp", "aspect_weights", "allow_inconsistent", "centrality"):
        if key in options:
            defn[key] = options[key]
    defn["couplings"] += list(options.get("couplings") or [])


def parse_xfmv(data: bytes, *, options: dict | None = None, max_functions: int | None = None,
               max_couplings: int | None = None) -> tuple[dict, list[str]]:
    """Turn an ``.xfmv`` file into a definition dict for ``SystemDefinition.model_validate`` (SPEC §2.1).

    Returns ``(definition, defaulted)``; ``defaulted`` says in words what was
    filled in or changed. ``options`` (name, description, variability,
    components, ahp, aspect_weights, allow_inconsistent, centrality, couplings)
    supplies what FMV cannot store. Raises :class:`DefinitionError` for unsafe,
    malformed or non-FMV XML and for options naming unknown units, and
    :class:`NetworkTooLarge` for more than ``max_functions`` functions (counted before any is
    read) or names coupling more than ``max_couplings`` pairs of functions.
    """
    notes: list[str] = []
    root = _read_root(data)
    units, by_nr = _functions(root, notes, max_functions)
    _aspects(root, units, by_nr, notes)
    defn: dict[str, Any] = {"name": DEFAULT_NAME, "units": units,
                            "couplings": _couplings(root, units, by_nr, notes, max_couplings)}
    options = {} if options is None else options
    _apply_options(defn, options, notes)
    if "name" not in options:
        notes.append(f"FMV stores no model name; name set to {DEFAULT_NAME!r}")
    plain = [u["id"] for u in units if "variability" not in u]
    if plain:
        notes.append(f"units without variability get [1,0,0,0] in both dimensions: {', '.join(plain)}")
    bare = [u["id"] for u in units if not u.get("component")]
    if bare:
        notes.append(f"units without a component (FMV has none): {', '.join(bare)}")
    for key, what in (("ahp", "the SPEC §2.2 default AHP matrices are used"),
                      ("aspect_weights", "no aspect weights: every edge weighs 1.0"),
                      ("centrality", "centrality lambda defaults to 0.5")):
        if key not in options:
            notes.append(what)
    return defn, notes


def load_xfmv(data: bytes, *, options: dict | None = None, max_functions: int | None = None,
              max_couplings: int | None = None) -> tuple[SystemDefinition, list[str]]:
    """:func:`parse_xfmv` then pydantic validation; a ValidationError becomes a DefinitionError."""
    from pydantic import ValidationError

    body, notes = parse_xfmv(data, options=options, max_functions=max_functions, max_couplings=max_couplings)
    try:
        return SystemDefinition.model_validate(body), notes
    except ValidationError as exc:
        raise DefinitionError([{"loc": list(e["loc"]), "msg": e["msg"]} for e in exc.errors()]) from None
