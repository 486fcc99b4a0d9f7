"""What the bridge keeps of a Sparkplug B edge node (docs/bridge.md, "Sparkplug B"): a topic read
into its parts, the state of the node and of each of its devices (aliases, datatypes, ``bdSeq``,
``seq``, online or stale), what a message left of it, and the id of a Sparkplug B reading.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Any

from app.bridge import sparkplug_b
from app.bridge.mapping import SPARKPLUG_NAMESPACE, SparkplugAddress
from app.bridge.readings import ID_HEX_DIGITS, Reading, Rejected

ID_PREFIX = "spb:"
#: how long the bridge waits for the births it asked for before it asks again
REBIRTH_RETRY_S = 10.0
#: the digests of the messages read lately, kept to recognise one delivered again
SEEN_KEPT = 4096
SEQ_MODULUS = 256
NODE_KINDS = ("NBIRTH", "NDEATH", "NDATA", "NCMD")
DEVICE_KINDS = ("DBIRTH", "DDEATH", "DDATA", "DCMD")

#: what a device (or the edge node itself) is to the bridge
ONLINE, STALE, UNBORN, AWAITING = "online", "stale", "unborn", "awaiting_rebirth"


def reading_id(address: SparkplugAddress, metric: str, bdseq: int | None, seq: int | None, timestamp_ms: int) -> str:
    """The id of the reading a metric gives: its group, edge node, device and name, the birth's
    ``bdSeq``, the message's ``seq`` and the metric's timestamp (ms), hashed. A message delivered
    again gives the same ids."""
    parts = (address.group, address.node, address.device or "", metric, "" if bdseq is None else str(bdseq),
             "" if seq is None else str(seq), str(timestamp_ms))
    return ID_PREFIX + hashlib.sha256("\n".join(parts).encode()).hexdigest()[:ID_HEX_DIGITS]


@dataclass(frozen=True)
class SparkplugTopic:
    """``spBv1.0/{group}/{message type}/{edge node}[/{device}]``."""

    group: str
    kind: str
    node: str
    device: str | None

    @classmethod
    def parse(cls, topic: str) -> SparkplugTopic | None:
        """The topic's parts, or ``None`` when it is no Sparkplug B message topic of an edge node
        (``spBv1.0/STATE/…``, or a shape the specification does not have)."""
        parts = topic.split("/")
        if len(parts) not in (4, 5) or parts[0] != SPARKPLUG_NAMESPACE:
            return None
        kind = parts[2]
        if (len(parts) == 4 and kind not in NODE_KINDS) or (len(parts) == 5 and kind not in DEVICE_KINDS):
            return None
        return cls(parts[1], kind, parts[3], parts[4] if len(parts) == 5 else None)


@dataclass(frozen=True)
class Entity:
    """A device, or the edge node itself (device ``""``): its status and its birth's aliases."""

    status: str = UNBORN
    #: every alias its birth gave
    known: frozenset[int] = frozenset()
    #: alias -> metric name, and metric name -> datatype, of its birth's metrics
    names: Mapping[int, str] = field(default_factory=dict)
    types: Mapping[str, int] = field(default_factory=dict)
    since: float = 0.0
    why: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"status": self.status, "known": sorted(self.known), "names": {str(k): v for k, v in self.names.items()},
                "types": dict(self.types), "since": self.since, "why": self.why}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Entity:
        names = {int(k): str(v) for k, v in data["names"].items()}
        types = {str(k): int(v) for k, v in data["types"].items()}
        return cls(str(data["status"]), frozenset(int(a) for a in data["known"]), names, types, float(data["since"]),
                   str(data.get("why", "")))


@dataclass(frozen=True)
class Node:
    """An edge node: its session (``bdseq``), its last ``seq``, and its mapped devices ("" the node)."""

    bdseq: int | None
    seq: int | None
    entities: Mapping[str, Entity]

    def to_json(self) -> str:
        return json.dumps({"bdseq": self.bdseq, "seq": self.seq,
                           "entities": {k: e.to_json() for k, e in self.entities.items()}}, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> Node:
        data = json.loads(text)
        return cls(data["bdseq"], data["seq"], {k: Entity.from_json(v) for k, v in data["entities"].items()})


@dataclass(frozen=True)
class Dropped:
    """A message of a device whose readings are not applied: why (``stale``, ``unborn``,
    ``unknown_alias``, ``awaiting_rebirth``) and in words."""

    source: str
    reason: str
    detail: str


@dataclass
class SparkplugRead:
    """What one message gave: readings, what could not be read, what was not applied, and the
    edge node's state after it (committed with the readings)."""

    sources: list[str]
    readings: list[Reading] = field(default_factory=list)
    rejected: list[Rejected] = field(default_factory=list)
    dropped: list[Dropped] = field(default_factory=list)
    duplicate: bool = False
    node_key: tuple[str, str] | None = None
    node_after: Node | None = None
    digest: str | None = None


def birth_aliases(payload: sparkplug_b.Payload) -> tuple[frozenset[int], dict[int, str], dict[str, int]]:
    known, names, types = set(), {}, {}
    for m in payload.metrics:
        if m.alias is not None:
            known.add(m.alias)
            if m.name is not None:
                names[m.alias] = m.name
        if m.name is not None and m.datatype:
            types[m.name] = m.datatype
    return frozenset(known), names, types


def stamp_of(ms: int) -> datetime:
    try:
        return datetime.fromtimestamp(ms / 1000.0, timezone.utc)
    except (OverflowError, OSError, ValueError):
        raise ValueError(f"the timestamp {ms} ms is outside the times a clock shows") from None


