"""Sparkplug B messages for the bridge's tests, as an edge node publishes them: births with names,
aliases and datatypes, data by alias only, deaths with their bdSeq. Encoded with protobuf and the
schema of app/bridge/sparkplug_b.py, which test_sparkplug.py checks against payloads that
pysparkplug made."""

from __future__ import annotations

from typing import Any

from app.bridge import sparkplug_b as spb

GROUP, NODE, DEVICE = "plant-a", "unit3-edge", "hp-rotor"
#: the gauge's metrics: name -> (alias, datatype)
METRICS = {"Crack/Depth mm": (1, spb.DOUBLE), "Crack/Sigma mm": (2, spb.FLOAT), "Counter/Cycles": (3, spb.INT64),
           "Temperature": (4, spb.INT16)}


def payload(metrics: list[dict[str, Any]], *, timestamp: int, seq: int | None) -> bytes:
    message = spb.PayloadMessage()
    message.timestamp = timestamp
    if seq is not None:
        message.seq = seq
    for m in metrics:
        spb.encode_metric(message.metrics.add(), **m)
    return bytes(message.SerializeToString())


def topic(kind: str, group: str = GROUP, node: str = NODE, device: str | None = DEVICE) -> str:
    if kind.startswith("N"):
        return f"spBv1.0/{group}/{kind}/{node}"
    return f"spBv1.0/{group}/{kind}/{node}/{device}"


def nbirth(bdseq: int, ts: int, metrics: dict[str, tuple[int, int]] | None = None) -> bytes:
    """The edge node's birth: seq 0, its bdSeq, its own metrics (none mapped but bdSeq)."""
    items = [{"name": "bdSeq", "timestamp": ts, "datatype": spb.INT64, "value": bdseq},
             {"name": "Node Control/Rebirth", "timestamp": ts, "datatype": spb.BOOLEAN, "value": False}]
    for name, (alias, datatype) in (metrics or {}).items():
        items.append({"name": name, "alias": alias, "timestamp": ts, "datatype": datatype, "value": 0})
    return payload(items, timestamp=ts, seq=0)


def ndeath(bdseq: int, ts: int) -> bytes:
    return payload([{"name": "bdSeq", "timestamp": ts, "datatype": spb.INT64, "value": bdseq}], timestamp=ts, seq=None)


def dbirth(seq: int, ts: int, metrics: dict[str, tuple[int, int]] | None = None, *, values: dict[str, Any] | None = None
           ) -> bytes:
    """A device's birth: every metric with its name, alias, datatype and current value."""
    values = values or {}
    items = [{"name": name, "alias": alias, "timestamp": ts, "datatype": datatype, "value": values.get(name, 0)}
             for name, (alias, datatype) in (metrics or METRICS).items()]
    return payload(items, timestamp=ts, seq=seq)


def ddata(seq: int, ts: int, values: dict[str, Any], *, aliases: dict[str, int] | None = None,
          by_name: bool = False) -> bytes:
    """A device's data: its metrics by alias only and without their datatypes (the birth gave
    both), as edge nodes send them; ``aliases`` overrides some, ``by_name`` names them instead."""
    message = spb.PayloadMessage()
    message.timestamp = ts
    message.seq = seq
    for name, value in values.items():
        alias, datatype = METRICS.get(name, (None, spb.DOUBLE))
        alias = (aliases or {}).get(name, alias)
        metric = message.metrics.add()
        spb.encode_metric(metric, name=name if by_name else None, alias=None if by_name else alias, timestamp=ts,
                          datatype=datatype, value=value)
        metric.ClearField("datatype")
    return bytes(message.SerializeToString())


def ddeath(seq: int, ts: int) -> bytes:
    return payload([], timestamp=ts, seq=seq)


def source_toml(*, asset: str, name: str = "rotor-crack", component: str = "c1",
                address: str = f"{GROUP}/{NODE}/{DEVICE}") -> str:
    return f"""
[[sources]]
name = "{name}"
sparkplug = "{address}"
asset = "{asset}"
component = "{component}"
value = "Crack/Depth mm"
unit = "mm"
sigma = "Crack/Sigma mm"
cycles = "Counter/Cycles"
"""
