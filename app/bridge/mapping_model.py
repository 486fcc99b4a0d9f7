"""What the bridge runs with once its mapping file is read and checked (:func:`app.bridge.mapping.load_mapping`):
the sources, the broker, what is published, and the problems found, each at its key's line.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from app.bridge.lines import KeyLines, dotted
from app.bridge.lines import Path as KeyPath
from app.bridge.mapping_schema import (
    LOAD_UNITS,
    BrokerSettings,
    DeadLetterSettings,
    EventPublishSettings,
    OpcUaServerSettings,
    OpcUaSettings,
    QueueSettings,
    RulPublishSettings,
    ServiceSettings,
)
from app.bridge.topics import TopicPattern, TopicTemplate

# --- what the bridge runs with ----------------------------------------------------------------------

#: the file names read as YAML (any other as TOML)
YAML_SUFFIXES = (".yaml", ".yml")

#: the first level of every Sparkplug B topic (the specification's namespace)
SPARKPLUG_NAMESPACE = "spBv1.0"


@dataclass(frozen=True)
class SparkplugAddress:
    """Where a Sparkplug B source's metrics come from: an edge node of a group, and one of its
    devices (``None``: the edge node's own metrics, of NBIRTH and NDATA)."""

    group: str
    node: str
    device: str | None

    def __str__(self) -> str:
        return "/".join(p for p in (self.group, self.node, self.device) if p is not None)

    @property
    def filter(self) -> str:
        """The subscription of everything the edge node publishes: its own messages (NBIRTH, NDATA,
        NDEATH) and those of all its devices, whose ``seq`` the node's count includes."""
        return f"{SPARKPLUG_NAMESPACE}/{self.group}/+/{self.node}/#"


@dataclass(frozen=True)
class Source:
    """One mapped source: a topic filter feeding one kind of reading of an asset's component(s)."""

    index: int
    name: str
    pattern: TopicPattern | None
    asset: str
    #: the component, or the name of the topic capture that names it
    component: str | None
    capture: str | None
    #: the components it may feed (the one named, or those a capture may name)
    components: tuple[str, ...]
    kind: Literal["crack", "load", "cycles"]
    value: tuple[str, ...]
    unit: str
    sigma: tuple[str, ...] | None
    stress_ratio: tuple[str, ...] | None
    cycles: tuple[str, ...]
    timestamp: tuple[str, ...]
    timestamp_unit: Literal["s", "ms"]
    #: a Sparkplug B source: its edge node and device (then ``value``, ``sigma``, ``stress_ratio``
    #: and ``cycles`` each hold one metric name, and the metric's own timestamp is the reading's)
    sparkplug: SparkplugAddress | None = None
    #: an OPC UA source: ``value`` and ``cycles`` each hold a node id, the value's source timestamp
    #: is the reading's (and its ``pattern`` is ``None``: it reads no topic)
    opcua: bool = False

    @property
    def load_kind(self) -> str | None:
        return LOAD_UNITS[self.unit] if self.kind == "load" else None

    def convert(self, value: float) -> float:
        """A payload's number in the service's unit: metres, MPa or newtons (a quotient by 1,000 for
        millimetres, so that 12.79 mm is the float 12.79 / 1000, as a hand conversion gives)."""
        if self.unit == "mm":
            return value / 1000.0
        if self.unit == "kN":
            return value * 1000.0
        return value

    def component_for(self, captures: dict[str, str]) -> str | None:
        """The component a message's topic names (``None``: a capture outside ``components``)."""
        if self.capture is None:
            return self.component
        got = captures.get(self.capture)
        return got if got in self.components else None


@dataclass(frozen=True)
class Broker:
    host: str
    port: int
    tls: bool
    settings: BrokerSettings
    password: str | None


@dataclass(frozen=True)
class Publish:
    """What the bridge publishes: the RUL summaries, the alert events, or both (``None``: not those)."""

    tenant: str
    timeout_s: float
    rul: RulPublishSettings | None
    rul_topic: TopicTemplate | None
    events: EventPublishSettings | None
    events_topic: TopicTemplate | None
    #: the assets whose results are published: those the sources name
    assets: frozenset[str]
    #: the OPC UA server the results are written to as well (``None``: none)
    opcua: OpcUaServerSettings | None = None
    #: the mapped (asset, component) pairs, in the mapping's order
    components: tuple[tuple[str, str], ...] = ()

    def rul_topic_for(self, asset: str, component: str) -> str:
        if self.rul_topic is None:
            raise ValueError("the mapping publishes no RUL summaries")
        return self.rul_topic.render({"tenant": self.tenant, "asset": asset, "component": component})

    def event_topic_for(self, asset: str, component: str, kind: str) -> str:
        if self.events_topic is None:
            raise ValueError("the mapping publishes no alert events")
        return self.events_topic.render({"tenant": self.tenant, "asset": asset, "component": component,
                                         "type": kind})


@dataclass(frozen=True)
class Mapping:
    path: Path
    broker: Broker
    service: ServiceSettings
    service_url: str
    service_key: str | None
    queue: QueueSettings
    dead_letter: DeadLetterSettings
    listen: tuple[str, int] | None
    sources: tuple[Source, ...]
    lines: KeyLines = field(repr=False)
    publish: Publish | None = None
    opcua: OpcUaSettings | None = None

    @property
    def filters(self) -> tuple[str, ...]:
        """The subscription filters, each once, in the order the sources name them."""
        return tuple(dict.fromkeys(s.pattern.filter for s in self.sources if s.pattern is not None))

    @property
    def sparkplug_sources(self) -> tuple[Source, ...]:
        return tuple(s for s in self.sources if s.sparkplug is not None)

    @property
    def opcua_sources(self) -> tuple[Source, ...]:
        return tuple(s for s in self.sources if s.opcua)

    def matching(self, topic: str) -> list[tuple[Source, dict[str, str]]]:
        """The MQTT (JSON) sources whose filter matches ``topic``, with its captures."""
        out = []
        for source in self.sources:
            if source.sparkplug is not None or source.pattern is None:
                continue
            captures = source.pattern.match(topic)
            if captures is not None:
                out.append((source, captures))
        return out

    def where(self, path: KeyPath, message: str) -> Problem:
        return Problem(self.path, self.lines.line_of(path), path, message)


@dataclass(frozen=True)
class Problem:
    file: Path
    line: int | None
    path: KeyPath
    message: str

    def __str__(self) -> str:
        place = f"{self.file}:{self.line}" if self.line is not None else str(self.file)
        return f"{place}: {dotted(self.path)}: {self.message}" if self.path else f"{place}: {self.message}"


class MappingError(Exception):
    """The mapping cannot be used: every problem found, each with its file line."""

    def __init__(self, problems: Sequence[Problem]) -> None:
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))

def in_order(problems: list[Problem]) -> list[Problem]:
    return sorted(problems, key=lambda p: (p.line is None, p.line or 0))
