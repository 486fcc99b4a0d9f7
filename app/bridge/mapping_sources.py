"""The mapping's ``[[sources]]`` read into :class:`~app.bridge.mapping_model.Source`: payload paths,
units, topic filters and captures, Sparkplug B addresses and metrics, OPC UA node ids, and one
source per component and kind (docs/bridge.md).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any, Literal
from urllib.parse import urlsplit

from app.bridge.lines import Path as KeyPath
from app.bridge.mapping_model import SPARKPLUG_NAMESPACE, Source, SparkplugAddress
from app.bridge.mapping_schema import COMPONENT_ID, CRACK_UNITS, FIELD_PATH, LOAD_UNITS, OpcUaSettings, SourceSettings
from app.bridge.topics import TopicPattern


def _field_path(text: str | None, where: KeyPath, problem: Any) -> tuple[str, ...] | None:
    if text is None:
        return None
    if not FIELD_PATH.match(text):
        problem(where, f"{text!r} is not a field of the payload: a key, or keys joined by dots (data.crack_mm)")
        return None
    return tuple(text.split("."))


def read_sources(settings: Sequence[tuple[int, SourceSettings]], problem: Any) -> list[Source]:
    sources: list[Source] = []
    names: dict[str, int] = {}
    feeding: dict[tuple[str, str, str], int] = {}
    #: (asset, component) → the source whose readings take their cycles from its counter
    counted: dict[tuple[str, str], int] = {}
    name_of = {i: s.name or s.topic or s.sparkplug or "" for i, s in settings}
    for i, s in settings:
        at: KeyPath = ("sources", i)
        name = name_of[i]
        if name in names:
            problem((*at, "name"), f"the name {name!r} is taken by sources[{names[name]}]")
        names.setdefault(name, i)
        address: SparkplugAddress | None = None
        given = [k for k in ("topic", "sparkplug", "opcua") if getattr(s, k) is not None]
        pattern: TopicPattern | None = None
        if len(given) > 1:
            problem((*at, given[1]), "give one of topic (an MQTT topic with JSON payloads), sparkplug (a Sparkplug B "
                                     f"group/edge node/device) or opcua (an OPC UA node id), not {' and '.join(given)}")
            continue
        if s.kind == "cycles" and not _counter_fields(s, at, problem):
            continue
        if s.kind != "cycles" and s.unit is None:
            problem((*at, "unit"), "is missing")
            continue
        if s.kind != "cycles" and s.cycles is None and s.topic is None:
            problem((*at, "cycles"), "is missing")
            continue
        if s.opcua is None and s.value is None:
            problem((*at, "value"), "is missing")
            continue
        if s.opcua is not None:
            if not _opcua_fields(s, at, problem):
                continue
        elif s.sparkplug is not None:
            try:
                address = _sparkplug_address(s.sparkplug)
                pattern = TopicPattern.parse(address.filter)
            except ValueError as exc:
                problem((*at, "sparkplug"), str(exc))
                continue
            if not _sparkplug_fields(s, at, problem):
                continue
        elif s.topic is None:
            problem((*at, "topic"), "is missing: give topic (an MQTT topic with JSON payloads), sparkplug "
                                    "(a Sparkplug B group/edge node/device) or opcua (an OPC UA node id)")
            continue
        else:
            if s.topic.split("/")[0] == SPARKPLUG_NAMESPACE:
                problem((*at, "topic"), f"{s.topic!r} is in the Sparkplug B namespace, whose payloads are protobuf, "
                                        "not JSON: write sparkplug = \"group/edge node/device\" instead of topic")
                continue
            try:
                pattern = TopicPattern.parse(s.topic)
            except ValueError as exc:
                problem((*at, "topic"), str(exc))
                continue
            if s.timestamp is None and s.kind != "cycles":
                problem((*at, "timestamp"), "is missing")
        if "{" in s.asset or "}" in s.asset:
            problem((*at, "asset"), "the asset is named in full (an id, checked at start-up), never by a capture")
        capture = None
        found = re.match(r"^\{([A-Za-z_][A-Za-z0-9_]*)\}$", s.component)
        if found:
            capture = found.group(1)
            captured = pattern.capture_names if pattern is not None else ()
            if capture not in captured:
                problem((*at, "component"), f"{s.component} is not a capture of the topic {s.topic!r}"
                        + (f" (it has {', '.join('{' + n + '}' for n in captured)})" if captured else ""))
            if s.components is None:
                problem((*at, "component"), "a component taken from the topic needs the list of those it may be: "
                        "components = [\"…\"]")
            components = tuple(s.components or ())
        else:
            if not COMPONENT_ID.match(s.component):
                problem((*at, "component"), f"{s.component!r} is not a component id (letters, digits, _ . : -)")
            if s.components is not None:
                problem((*at, "components"), "components lists what a topic capture may name; "
                        "this source names its component")
            components = (s.component,)
        for k, c in enumerate(components):
            if not COMPONENT_ID.match(c):
                problem((*at, "components", k), f"{c!r} is not a component id (letters, digits, _ . : -)")
        if s.kind == "cycles":
            pass
        elif s.kind == "crack":
            if s.unit not in CRACK_UNITS:
                problem((*at, "unit"), f"a crack reading is in m or mm, not {s.unit!r}")
            if s.stress_ratio is not None:
                problem((*at, "stress_ratio"), "stress_ratio belongs to a load source (kind = \"load\")")
        else:
            if s.unit not in LOAD_UNITS:
                problem((*at, "unit"), f"a load is a stress range in MPa or a force range in N or kN, not {s.unit!r}")
            if s.sigma is not None:
                problem((*at, "sigma"), "sigma belongs to a crack source")
        value: tuple[str, ...] | None
        cycles: tuple[str, ...] | None
        stamp: tuple[str, ...] | None
        sigma: tuple[str, ...] | None
        ratio: tuple[str, ...] | None
        if s.opcua is not None:  # node ids: the value's and the cycle counter's
            value, cycles, stamp, sigma, ratio = (s.opcua,), (s.cycles or "",), (), None, None
        elif address is not None:  # metric names, whole: they may hold '/', '.' and spaces
            value, cycles, stamp = (s.value or "",), (s.cycles or "",), ()
            sigma = (s.sigma,) if s.sigma is not None else None
            ratio = (s.stress_ratio,) if s.stress_ratio is not None else None
        else:
            value = _field_path(s.value, (*at, "value"), problem)
            # no cycles: the latest value of the component's cycle counter (a kind = "cycles" source)
            cycles = _field_path(s.cycles, (*at, "cycles"), problem) if s.cycles is not None else ()
            stamp = _field_path(s.timestamp, (*at, "timestamp"), problem) if s.timestamp is not None else ()
            if s.cycles is None and s.kind != "cycles":
                counted.update({(s.asset, c): i for c in components})
            sigma = _field_path(s.sigma, (*at, "sigma"), problem)
            ratio = _field_path(s.stress_ratio, (*at, "stress_ratio"), problem)
        for c in components:
            key = (s.asset, c, s.kind)
            if key in feeding:
                j = feeding[key]
                what = {"crack": "crack readings", "load": "load records", "cycles": "cycle counts"}[s.kind]
                problem((*at, "components" if capture else "component"),
                        f"component {c!r} of asset {s.asset} already takes its {what} from sources[{j}] "
                        f"({name_of[j]}); one source per component and kind")
            else:
                feeding[key] = i
        if value is None or cycles is None or stamp is None:
            continue
        unit: Literal["s", "ms"] = "ms" if address is not None else s.timestamp_unit or "s"
        sources.append(Source(i, name, pattern, s.asset, None if capture else s.component, capture, components,
                              s.kind, value, s.unit or "", sigma, ratio, cycles, stamp, unit, address,
                              s.opcua is not None))
    missing: dict[int, str] = {}  # one problem per source: its first component without a counter
    for (asset, component), i in counted.items():
        if (asset, component, "cycles") not in feeding:
            missing.setdefault(i, component)
    for i, component in missing.items():
        problem(("sources", i, "cycles"), f"is missing: give the payload's field of the cycles, or map a cycle "
                                          f"counter of component {component!r} (a source with kind = \"cycles\")")
    return sources


def _counter_fields(s: SourceSettings, at: KeyPath, problem: Any) -> bool:
    """A cycle counter source: an MQTT topic whose payload's ``value`` is the count, and none of the
    keys of a reading; ``False`` when it cannot be used."""
    if s.topic is None:
        problem((*at, "kind"), "a cycle counter of its own reads an MQTT topic (topic = ...); a Sparkplug B source "
                               "names its counter's metric in cycles, an OPC UA source its counter's node")
        return False
    return _refused_keys(s, ("unit", "sigma", "stress_ratio", "cycles", "timestamp", "timestamp_unit"), at, problem,
                         "a cycle counter's payload gives the count (value) alone: leave {key} out")


def _refused_keys(s: SourceSettings, keys: tuple[str, ...], at: KeyPath, problem: Any, why: str) -> bool:
    """A problem at each of ``keys`` the source sets although its kind takes none (``why`` names the
    key as ``{key}``); ``False`` when there was one."""
    given = [key for key in keys if getattr(s, key) is not None]
    for key in given:
        problem((*at, key), why.format(key=key))
    return not given


def _opcua_fields(s: SourceSettings, at: KeyPath, problem: Any) -> bool:
    """An OPC UA source: its node ids (``opcua`` the value's, ``cycles`` the cycle counter's) read as
    OPC UA writes them, and the keys it does not take; ``False`` when it cannot be used."""
    ok = True
    ok = _refused_keys(s, ("timestamp", "timestamp_unit"), at, problem,
                       "an OPC UA source takes each reading's time from its value's source timestamp: "
                       "leave {key} out") and ok
    ok = _refused_keys(s, ("sigma", "stress_ratio"), at, problem,
                       "an OPC UA source takes no {key} (one node's value is one reading's value)") and ok
    if s.components is not None or re.match(r"^\{.*\}$", s.component):
        problem((*at, "components" if s.components is not None else "component"),
                "an OPC UA source names its component; there is no topic capture to take it from")
        ok = False
    if s.value is not None:
        problem((*at, "value"), "an OPC UA source reads its number from the value of its node (opcua): "
                                "leave value out")
        ok = False
    try:
        from asyncua import ua
    except ImportError:  # pragma: no cover - the bridge extra has it
        problem((*at, "opcua"), "OPC UA sources need asyncua: pip install 'resonance[bridge]'")
        return False
    for key in ("opcua", "cycles"):
        text = getattr(s, key)
        try:
            ua.NodeId.from_string(text)
        except (ValueError, TypeError, ua.UaError):
            problem((*at, key), f"{text!r} is not an OPC UA node id: write ns=2;s=Unit3.HPRotor.Crack (a string "
                                "id) or ns=2;i=1001 (a number)")
            ok = False
    if ok and s.opcua == s.cycles:
        problem((*at, "cycles"), "the value and the cycle counter are two nodes")
        ok = False
    return ok


def check_opcua(settings: OpcUaSettings | None, sources: Sequence[Source], problem: Any) -> None:
    """The ``[opcua]`` table: there when a source reads a node, its URL ``opc.tcp://host:port``."""
    readers = [s for s in sources if s.opcua]
    if settings is None:
        if readers:
            problem(("sources", readers[0].index, "opcua"), "an OPC UA source needs an [opcua] table with the "
                                                            "server's url (opc.tcp://host:4840)")
        return
    parts = urlsplit(settings.url)
    if parts.scheme != "opc.tcp" or not parts.hostname:
        problem(("opcua", "url"), f"the server's URL starts with opc.tcp:// and names a host, not {settings.url!r}")
    if settings.reconnect_min_s > settings.reconnect_max_s:
        problem(("opcua", "reconnect_min_s"), "must not exceed reconnect_max_s")


_SPARKPLUG_ID_BAD = ("/", "+", "#", "\x00")


def _sparkplug_address(text: str) -> SparkplugAddress:
    """``group/edge node`` or ``group/edge node/device``, each id as Sparkplug allows it (not empty,
    no '/', '+', '#'); a ``ValueError`` saying what is wrong."""
    parts = text.split("/")
    if len(parts) not in (2, 3) or any(not p for p in parts):
        raise ValueError(f"{text!r} is not a Sparkplug B address: write \"group/edge node/device\" (a device's "
                         "metrics) or \"group/edge node\" (the edge node's own)")
    for part in parts:
        if any(ch in part for ch in _SPARKPLUG_ID_BAD) or part != part.strip():
            raise ValueError(f"{part!r} in {text!r} is not a Sparkplug B id: no '+', '#', NUL, or spaces around it")
    return SparkplugAddress(parts[0], parts[1], parts[2] if len(parts) == 3 else None)


def _sparkplug_fields(s: SourceSettings, at: KeyPath, problem: Any) -> bool:
    """The keys a Sparkplug B source takes (its metrics' names) and those it does not; ``False``
    when it cannot be used."""
    ok = True
    ok = _refused_keys(s, ("timestamp", "timestamp_unit"), at, problem,
                       "a Sparkplug B source takes each reading's time from its metric's timestamp "
                       "(else the payload's): leave {key} out") and ok
    if s.components is not None or re.match(r"^\{.*\}$", s.component):
        problem((*at, "components" if s.components is not None else "component"),
                "a Sparkplug B source names its component; there is no topic capture to take it from")
        ok = False
    for key in ("value", "cycles", "sigma", "stress_ratio"):
        metric = getattr(s, key)
        if metric is not None and (not metric.strip() or "\x00" in metric):
            problem((*at, key), f"{metric!r} is not a metric name: the name of the metric of the births, "
                                "as the edge node gives it (\"Crack/Depth mm\")")
            ok = False
    names = [getattr(s, k) for k in ("value", "cycles", "sigma", "stress_ratio") if getattr(s, k) is not None]
    if len(set(names)) != len(names):
        problem((*at, "cycles"), "value, cycles, sigma and stress_ratio name different metrics")
        ok = False
    return ok


