"""Sparkplug B payloads: the schema of Eclipse Tahu's ``sparkplug_b.proto`` (the part a host
application reading numbers needs), decoded and encoded with Google's ``protobuf`` runtime.

The schema is declared here as a descriptor rather than generated code, so that no build step
and no second MQTT client comes with it. The fields it leaves out (a metric's metadata,
properties, data sets, templates, extensions) are kept by protobuf as unknown fields when a
payload holds them: a payload is read all the same, and those metrics give no number.

Field numbers and types are those of the specification (Sparkplug 3.0, chapter 6):

- ``Payload``: ``timestamp`` 1 (uint64, ms), ``metrics`` 2, ``seq`` 3 (uint64), ``uuid`` 4, ``body`` 5;
- ``Payload.Metric``: ``name`` 1, ``alias`` 2 (uint64), ``timestamp`` 3 (uint64, ms), ``datatype`` 4
  (uint32), ``is_historical`` 5, ``is_transient`` 6, ``is_null`` 7, and the ``value`` one-of:
  ``int_value`` 10 (uint32), ``long_value`` 11 (uint64), ``float_value`` 12, ``double_value`` 13,
  ``boolean_value`` 14, ``string_value`` 15, ``bytes_value`` 16.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import DecodeError

#: Sparkplug B data types (the specification's table 6.4.16) that hold a number
INT8, INT16, INT32, INT64 = 1, 2, 3, 4
UINT8, UINT16, UINT32, UINT64 = 5, 6, 7, 8
FLOAT, DOUBLE, BOOLEAN, STRING = 9, 10, 11, 12
_SIGNED_BITS = {INT8: 8, INT16: 16, INT32: 32, INT64: 64}
_NUMERIC = {INT8, INT16, INT32, INT64, UINT8, UINT16, UINT32, UINT64, FLOAT, DOUBLE}
DATATYPE_NAMES = {0: "Unknown", INT8: "Int8", INT16: "Int16", INT32: "Int32", INT64: "Int64", UINT8: "UInt8",
                  UINT16: "UInt16", UINT32: "UInt32", UINT64: "UInt64", FLOAT: "Float", DOUBLE: "Double",
                  BOOLEAN: "Boolean", STRING: "String", 13: "DateTime", 14: "Text", 15: "UUID", 16: "DataSet",
                  17: "Bytes", 18: "File", 19: "Template"}

_F = descriptor_pb2.FieldDescriptorProto


def _schema() -> tuple[Any, Any]:
    """The ``Payload`` and ``Payload.Metric`` message classes, in a descriptor pool of their own."""
    file = descriptor_pb2.FileDescriptorProto(name="resonance/sparkplug_b.proto", package="org.eclipse.tahu.protobuf",
                                              syntax="proto2")
    payload = file.message_type.add(name="Payload")
    metric = payload.nested_type.add(name="Metric")
    metric.oneof_decl.add(name="value")

    def field(message: Any, name: str, number: int, kind: int, *, repeated: bool = False,
              type_name: str | None = None, oneof: bool = False) -> None:
        f = message.field.add(name=name, number=number, type=kind,
                              label=_F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL)
        if type_name is not None:
            f.type_name = type_name
        if oneof:
            f.oneof_index = 0

    field(payload, "timestamp", 1, _F.TYPE_UINT64)
    field(payload, "metrics", 2, _F.TYPE_MESSAGE, repeated=True, type_name=".org.eclipse.tahu.protobuf.Payload.Metric")
    field(payload, "seq", 3, _F.TYPE_UINT64)
    field(payload, "uuid", 4, _F.TYPE_STRING)
    field(payload, "body", 5, _F.TYPE_BYTES)
    field(metric, "name", 1, _F.TYPE_STRING)
    field(metric, "alias", 2, _F.TYPE_UINT64)
    field(metric, "timestamp", 3, _F.TYPE_UINT64)
    field(metric, "datatype", 4, _F.TYPE_UINT32)
    field(metric, "is_historical", 5, _F.TYPE_BOOL)
    field(metric, "is_transient", 6, _F.TYPE_BOOL)
    field(metric, "is_null", 7, _F.TYPE_BOOL)
    for name, number, kind in (("int_value", 10, _F.TYPE_UINT32), ("long_value", 11, _F.TYPE_UINT64),
                               ("float_value", 12, _F.TYPE_FLOAT), ("double_value", 13, _F.TYPE_DOUBLE),
                               ("boolean_value", 14, _F.TYPE_BOOL), ("string_value", 15, _F.TYPE_STRING),
                               ("bytes_value", 16, _F.TYPE_BYTES)):
        field(metric, name, number, kind, oneof=True)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file)
    payload_class = message_factory.GetMessageClass(pool.FindMessageTypeByName("org.eclipse.tahu.protobuf.Payload"))
    metric_class = message_factory.GetMessageClass(
        pool.FindMessageTypeByName("org.eclipse.tahu.protobuf.Payload.Metric"))
    return payload_class, metric_class


PayloadMessage, MetricMessage = _schema()


class BadPayload(ValueError):
    """Bytes that are no Sparkplug B payload."""


@dataclass(frozen=True)
class Metric:
    """One metric of a payload, as read: its value is the one-of's Python value (``None``: none
    given, or ``is_null``), not yet interpreted by the datatype (see :func:`number`)."""

    name: str | None
    alias: int | None
    timestamp: int | None
    datatype: int | None
    is_null: bool
    field: str | None
    value: Any


@dataclass(frozen=True)
class Payload:
    timestamp: int | None
    seq: int | None
    metrics: tuple[Metric, ...]


def decode(raw: bytes) -> Payload:
    """The payload of a Sparkplug B message, or :class:`BadPayload` (bytes protobuf cannot read)."""
    message = PayloadMessage()
    try:
        message.ParseFromString(raw)
    except (DecodeError, RuntimeError, ValueError) as exc:
        raise BadPayload(f"the payload is not a Sparkplug B (protobuf) payload: {exc}") from None
    metrics = []
    for m in message.metrics:
        which = m.WhichOneof("value")
        metrics.append(Metric(m.name if m.HasField("name") else None, m.alias if m.HasField("alias") else None,
                              m.timestamp if m.HasField("timestamp") else None,
                              m.datatype if m.HasField("datatype") else None, bool(m.is_null), which,
                              getattr(m, which) if which is not None else None))
    return Payload(message.timestamp if message.HasField("timestamp") else None,
                   message.seq if message.HasField("seq") else None, tuple(metrics))


def number(metric: Metric, datatype: int | None) -> float:
    """A metric's value as a finite number, read by its datatype (the metric's own, else the one its
    birth gave: a DATA message may leave it out); a ``ValueError`` saying why it is none."""
    kind = metric.datatype if metric.datatype else datatype
    if metric.is_null or metric.field is None:
        raise ValueError("has no value (is_null)" if metric.is_null else "has no value")
    if kind is not None and kind not in _NUMERIC:
        raise ValueError(f"is a {DATATYPE_NAMES.get(kind, f'datatype {kind}')}, not a number")
    value = metric.value
    if metric.field in ("int_value", "long_value"):
        bits = _SIGNED_BITS.get(kind or 0)
        if bits is not None:  # two's complement in the unsigned field (specification 6.4.16)
            value &= (1 << bits) - 1
            if value >= 1 << (bits - 1):
                value -= 1 << bits
        return float(value)
    if metric.field in ("float_value", "double_value"):
        if not math.isfinite(value):
            raise ValueError("is not a finite number")
        return _shortest_float32(value) if metric.field == "float_value" else float(value)
    raise ValueError(f"holds a {metric.field.removesuffix('_value')}, not a number")


def _shortest_float32(value: float) -> float:
    """A Float metric's number as the decimal its sender wrote: the shortest that is the same
    32-bit float (0.05, not the 0.0500000007450581 the float's bits are)."""
    bits = struct.pack("<f", value)
    for digits in range(1, 10):
        candidate = float(f"{value:.{digits}g}")
        if struct.pack("<f", candidate) == bits:
            return candidate
    return float(value)


def encode_metric(message: Any, *, name: str | None = None, alias: int | None = None, timestamp: int | None = None,
                  datatype: int | None = None, value: Any = None) -> None:
    """Fill ``message`` (a ``MetricMessage``) with a metric; the value goes into the field its
    datatype names (``None``: ``is_null``)."""
    if name is not None:
        message.name = name
    if alias is not None:
        message.alias = alias
    if timestamp is not None:
        message.timestamp = timestamp
    if datatype is not None:
        message.datatype = datatype
    if value is None:
        message.is_null = True
    elif datatype == BOOLEAN or isinstance(value, bool):
        message.boolean_value = bool(value)
    elif datatype in (FLOAT,):
        message.float_value = float(value)
    elif datatype == DOUBLE or isinstance(value, float):
        message.double_value = float(value)
    elif datatype in (INT64, UINT64):
        message.long_value = int(value) & (2**64 - 1)
    elif datatype == STRING or isinstance(value, str):
        message.string_value = str(value)
    else:
        message.int_value = int(value) & (2**32 - 1)


def rebirth_request(timestamp_ms: int) -> bytes:
    """The NCMD payload that asks an edge node to publish its births again: the metric
    ``Node Control/Rebirth`` = true (specification 6.4.18)."""
    message = PayloadMessage()
    message.timestamp = timestamp_ms
    encode_metric(message.metrics.add(), name="Node Control/Rebirth", timestamp=timestamp_ms, datatype=BOOLEAN,
                  value=True)
    return bytes(message.SerializeToString())
