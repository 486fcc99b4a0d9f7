"""From an MQTT message to the readings the service takes: a measurement or a load record with
an ``id`` derived from where it came from, so that a message delivered twice is one reading."""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any, Literal

from app.bridge.mapping import Mapping, Source

#: ``mqtt:`` and 40 hex digits of a SHA-256: well within the service's 200 characters
ID_PREFIX = "mqtt:"
ID_HEX_DIGITS = 40


class Malformed(ValueError):
    """A message that gives no reading: why, for the log and the dead letter."""


@dataclass(frozen=True)
class Reading:
    """One reading to post: to ``/measurements`` (``kind`` measurement) or ``/loads`` (load)."""

    reading_id: str
    kind: Literal["measurement", "load"]
    asset: str
    source: str
    topic: str
    #: the item of the batch, as the service takes it
    body: dict[str, Any]


@dataclass(frozen=True)
class Rejected:
    """A message (or one source's share of it) that gives no reading."""

    source: str
    reason: str


def reading_id(topic: str, component: str, timestamp: datetime) -> str:
    """The measurement or load record id of a reading: the topic, the component and the payload's
    timestamp (as UTC, to the microsecond), hashed. The same message again gives the same id."""
    stamp = timestamp.astimezone(timezone.utc).isoformat(timespec="microseconds")
    digest = hashlib.sha256(f"{topic}\n{component}\n{stamp}".encode()).hexdigest()
    return ID_PREFIX + digest[:ID_HEX_DIGITS]


def _reject_constant(name: str) -> float:
    raise Malformed(f"the payload holds {name}, which is not a number JSON allows")


def decode(payload: bytes) -> dict[str, Any]:
    """The payload as a JSON object (NaN and infinities refused), or :class:`Malformed`."""
    try:
        text = payload.decode("utf-8")
    except UnicodeDecodeError:
        raise Malformed("the payload is not UTF-8 text") from None
    try:
        data = json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        raise Malformed(f"the payload is not JSON: {exc.msg} at character {exc.pos}") from None
    if not isinstance(data, dict):
        raise Malformed(f"the payload is JSON but not an object (a {type(data).__name__})")
    return data


def _field(data: dict[str, Any], path: tuple[str, ...]) -> Any:
    value: Any = data
    for i, key in enumerate(path):
        if isinstance(value, dict) and key in value:
            value = value[key]
        elif isinstance(value, list) and key.isdigit() and int(key) < len(value):
            value = value[int(key)]
        else:
            raise Malformed(f"the payload has no field {'.'.join(path[:i + 1])!r}")
    return value


def _present(data: dict[str, Any], path: tuple[str, ...]) -> bool:
    """Whether an optional field (sigma, stress ratio) is there and not null."""
    try:
        return _field(data, path) is not None
    except Malformed:
        return False


def _number(data: dict[str, Any], path: tuple[str, ...]) -> float:
    value = _field(data, path)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise Malformed(f"the field {'.'.join(path)!r} is {json.dumps(value)[:60]}, not a number")
    number = float(value)
    if not math.isfinite(number):
        raise Malformed(f"the field {'.'.join(path)!r} is not a finite number")
    return number


def _timestamp(data: dict[str, Any], source: Source) -> datetime:
    path = source.timestamp
    value = _field(data, path)
    name = ".".join(path)
    if isinstance(value, str):
        try:
            stamp = datetime.fromisoformat(value)
        except ValueError:
            raise Malformed(f"the field {name!r} is {value[:60]!r}, not an ISO 8601 time") from None
        return stamp if stamp.tzinfo is not None else stamp.replace(tzinfo=timezone.utc)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise Malformed(f"the field {name!r} is {json.dumps(value)[:60]}, not a time (ISO 8601 or epoch "
                        f"{'milli' if source.timestamp_unit == 'ms' else ''}seconds)")
    seconds = value / 1000.0 if source.timestamp_unit == "ms" else float(value)
    try:
        return datetime.fromtimestamp(seconds, timezone.utc)
    except (OverflowError, OSError, ValueError):
        raise Malformed(f"the field {name!r} is {value}, outside the times a clock shows") from None


#: the latest value of each component's cycle counter: (asset, component) → cycles
Counters = dict[tuple[str, str], float]


def reading_of(source: Source, component: str, topic: str, data: dict[str, Any],
               counters: Counters | None = None) -> Reading:
    """The reading ``source`` makes of a decoded payload, or :class:`Malformed`. A source that maps
    no cycles field takes the latest value of the component's cycle counter in ``counters``."""
    stamp = _timestamp(data, source)
    if source.cycles:
        cycles = _number(data, source.cycles)
    else:
        counted = (counters or {}).get((source.asset, component))
        if counted is None:
            raise Malformed(f"no count has come from the cycle counter of component {component!r} yet: a reading "
                            "without cycles takes the counter's latest")
        cycles = counted
    value = _number(data, source.value)
    sigma = _number(data, source.sigma) if source.sigma is not None and _present(data, source.sigma) else None
    ratio = _number(data, source.stress_ratio) \
        if source.stress_ratio is not None and _present(data, source.stress_ratio) else None
    return make_reading(source, component, topic, reading_id(topic, component, stamp), stamp, cycles, value,
                        sigma=sigma, stress_ratio=ratio)


def make_reading(source: Source, component: str, topic: str, rid: str, stamp: datetime, cycles: float, value: float,
                 *, sigma: float | None = None, stress_ratio: float | None = None) -> Reading:
    """The measurement (crack source) or load record (load source) of one reading: ``value`` and
    ``sigma`` in the source's unit, converted here to the service's."""
    value = source.convert(value)
    if source.kind == "crack":
        body: dict[str, Any] = {"component": component, "cycles": cycles, "value": value, "id": rid,
                                "timestamp": stamp.isoformat()}
        if sigma is not None:
            body["sigma_m"] = source.convert(sigma)
        return Reading(rid, "measurement", source.asset, source.name, topic, body)
    body = {"component": component, "cycles": cycles, "load": {str(source.load_kind): value}, "id": rid}
    if stress_ratio is not None:
        body["stress_ratio"] = stress_ratio
    return Reading(rid, "load", source.asset, source.name, topic, body)


def readings_of(mapping: Mapping, topic: str, payload: bytes,
                counters: Counters | None = None) -> tuple[list[Reading], list[Rejected]]:
    """Every reading a message gives, one per source whose filter matches its topic, and what could
    not be read (a payload that is no JSON object is rejected once per matching source). A cycle
    counter's message gives no reading: its count goes into ``counters``, for the readings after it."""
    matches = mapping.matching(topic)
    if not matches:
        return [], [Rejected("", f"no source of the mapping reads the topic {topic!r}")]
    readings: list[Reading] = []
    rejected: list[Rejected] = []
    data: dict[str, Any] | None = None
    try:
        data = decode(payload)
    except Malformed as exc:
        return [], [Rejected(source.name, str(exc)) for source, _ in matches]
    for source, captures in matches:
        component = source.component_for(captures)
        if component is None:
            named = captures.get(source.capture or "")
            rejected.append(Rejected(source.name, f"the topic names the component {named!r}, which is not among "
                                                  f"this source's components ({', '.join(source.components)})"))
            continue
        try:
            if source.kind == "cycles":
                if counters is not None:
                    counters[(source.asset, component)] = _number(data, source.value)
                else:
                    _number(data, source.value)
                continue
            readings.append(reading_of(source, component, topic, data, counters))
        except Malformed as exc:
            rejected.append(Rejected(source.name, str(exc)))
    return readings, rejected
