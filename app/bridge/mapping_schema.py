"""The mapping file's schema (docs/bridge.md, *The mapping file*): its tables and keys, with their
types, ranges and defaults, as pydantic models; and the units and load kinds a source may name.
"""

from __future__ import annotations

import re
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

#: the units a crack reading may come in (Source.convert turns them into metres)
CRACK_UNITS = ("m", "mm")
#: the units of a load source, and the load kind of the service each gives
LOAD_UNITS: dict[str, str] = {"MPa": "delta_sigma_mpa", "N": "delta_p_n", "kN": "delta_p_n"}
#: the load kinds each geometry takes (the service's rule, docs/duty.md)
GEOMETRY_LOADS: dict[str, tuple[str, ...]] = {"infinite_plate": ("delta_sigma_mpa",), "ct": ("delta_p_n",),
                                              "mt": ("delta_p_n", "delta_sigma_mpa")}
COMPONENT_ID = re.compile(r"^[A-Za-z0-9_.:-]{1,64}$")
ENV_REF = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::-([^}]*))?\}")
FIELD_PATH = re.compile(r"^[^.\s]+(\.[^.\s]+)*$")


# --- the file's schema ---------------------------------------------------------------------------

class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class BrokerSettings(_Table):
    url: str = "mqtt://127.0.0.1:1883"
    client_id: str = Field(min_length=1, max_length=128)
    protocol: Literal["3.1.1", "5"] = "3.1.1"
    keepalive_s: int = Field(30, ge=5, le=3600)
    #: MQTT 5: how long the broker keeps the session (subscriptions, unacknowledged messages) while
    #: the bridge is away; MQTT 3.1.1 sessions last until the broker's own expiry
    session_expiry_s: int = Field(7 * 86400, ge=60, le=2**32 - 1)
    #: MQTT 5: messages the broker may send before the bridge acknowledges any
    receive_maximum: int = Field(100, ge=1, le=65535)
    username: str | None = None
    password_env: str | None = None
    password_file: str | None = None
    ca_file: str | None = None
    reconnect_min_s: float = Field(0.5, gt=0, le=60)
    reconnect_max_s: float = Field(30.0, gt=0, le=3600)

    @field_validator("protocol", mode="before")
    @classmethod
    def _protocol_number(cls, value: Any) -> Any:
        return "5" if value == 5 else value


class ServiceSettings(_Table):
    url: str = "http://127.0.0.1:8000"
    key: str | None = None
    key_env: str | None = None
    key_file: str | None = None
    timeout_s: float = Field(30.0, gt=0, le=600)
    #: readings per request at most (the service takes 5,000)
    batch: int = Field(200, ge=1, le=5000)
    #: the longest wait between two attempts while the service is unavailable
    retry_max_s: float = Field(10.0, gt=0, le=600)
    #: how long the oldest queued reading may wait for others to share its request (0: post at once)
    linger_ms: float = Field(100.0, ge=0, le=10_000)


class QueueSettings(_Table):
    path: str = Field("var/bridge/queue.db", min_length=1)
    limit: int = Field(10_000, ge=1, le=100_000_000)
    #: "normal": a committed reading survives the bridge killed; "full": a power cut too (docs/bridge.md)
    synchronous: Literal["normal", "full"] = "normal"


class DeadLetterSettings(_Table):
    topic: str = "resonance/dead-letter"


class HttpSettings(_Table):
    #: ``host:port`` of /metrics, /healthz and /readyz; empty: none
    listen: str = "127.0.0.1:9108"


#: the placeholders of the RUL topic, and of the alert events' topic
RUL_PLACEHOLDERS = ("tenant", "asset", "component")
EVENT_PLACEHOLDERS = ("tenant", "asset", "component", "type")


class RulPublishSettings(_Table):
    """``[publish.rul]``: each component's RUL summary after each reading the service stored."""

    topic: str = "resonance/{tenant}/{asset}/{component}/rul"
    qos: int = Field(1, ge=0, le=2)
    #: retained: a subscriber that comes later gets the latest summary at once
    retain: bool = True


class EventPublishSettings(_Table):
    """``[publish.events]``: every alert event of the mapped assets, from the service's event feed."""

    topic: str = "resonance/{tenant}/{asset}/{component}/alerts"
    qos: int = Field(1, ge=0, le=2)
    retain: bool = False
    #: how often the event feed is read while it has nothing new
    poll_s: float = Field(2.0, ge=0.1, le=3600)
    #: the first start reads the feed from its end ("now": only events after it) or from its start
    start: Literal["now", "beginning"] = "now"


class OpcUaServerSettings(_Table):
    """``[publish.opcua]``: an OPC UA server the bridge exposes, with each mapped component's RUL
    summary and crack estimate under ``Objects/Resonance/{asset}/{component}/``."""

    endpoint: str = "opc.tcp://127.0.0.1:4841/resonance/"
    namespace: str = Field("urn:resonance:bridge", min_length=1, max_length=200)


class PublishSettings(_Table):
    """``[publish]``: results out, to the broker. Without the table nothing is published."""

    #: the {tenant} of the topics: the tenant the service's key belongs to (the service does not say)
    tenant: str | None = Field(None, min_length=1, max_length=100)
    #: how long a message may wait for the broker's acknowledgement before it is sent again
    timeout_s: float = Field(10.0, gt=0, le=600)
    rul: RulPublishSettings | None = None
    events: EventPublishSettings | None = None
    opcua: OpcUaServerSettings | None = None


class OpcUaSettings(_Table):
    """``[opcua]``: the OPC UA server the ``opcua`` sources subscribe to (security mode None)."""

    url: str
    #: the subscription's publishing interval, and the monitored items' sampling interval
    publishing_ms: float = Field(500.0, ge=10, le=3_600_000)
    sampling_ms: float = Field(100.0, ge=0, le=3_600_000)
    #: changes of one node the server keeps between two publishes (and while the bridge waits)
    queue_size: int = Field(100, ge=1, le=100_000)
    timeout_s: float = Field(10.0, gt=0, le=600)
    reconnect_min_s: float = Field(0.5, gt=0, le=60)
    reconnect_max_s: float = Field(30.0, gt=0, le=3600)


class SourceSettings(_Table):
    name: str | None = Field(None, min_length=1, max_length=100)
    #: an MQTT topic filter (JSON payloads), or, instead, a Sparkplug B ``group/edge node[/device]``
    topic: str | None = None
    sparkplug: str | None = None
    #: or an OPC UA node id (``ns=2;s=Unit3.HPRotor.Crack``) of the ``[opcua]`` server
    opcua: str | None = None
    asset: str = Field(min_length=1, max_length=36)
    component: str = Field(min_length=1, max_length=66)
    components: list[str] | None = Field(None, min_length=1)
    #: "cycles": a cycle counter, whose latest value is the cycles of the component's next reading
    #: that carries none (docs/bridge.md, *A cycle counter of its own*)
    kind: Literal["crack", "load", "cycles"] = "crack"
    #: where the number is: a payload field, a metric; an OPC UA source reads its node's value
    value: str | None = None
    unit: str | None = None
    sigma: str | None = None
    stress_ratio: str | None = None
    cycles: str | None = None
    timestamp: str | None = None
    timestamp_unit: Literal["s", "ms"] | None = None


class MappingFile(_Table):
    broker: BrokerSettings
    service: ServiceSettings = ServiceSettings()
    queue: QueueSettings = QueueSettings()
    dead_letter: DeadLetterSettings = DeadLetterSettings()
    http: HttpSettings = HttpSettings()
    publish: PublishSettings | None = None
    opcua: OpcUaSettings | None = None
    sources: list[SourceSettings] = Field(min_length=1)


