"""The bridge's mapping file: which broker, which service, where the local queue is, and which MQTT
topics feed which asset, component and reading (docs/bridge.md).

:func:`load_mapping` reads the TOML file (or a YAML one, ``.yaml``/``.yml``, with the same tables
and keys) and checks everything that can be checked without the service;
:func:`check_against_service` then checks the assets and components the sources name. Every
problem is reported with the line of the offending key (``mapping.toml:14: sources[1].unit: …``),
all of them at once.
"""

from __future__ import annotations

import difflib
import os
import re
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal
from urllib.parse import urlsplit

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from app.bridge.lines import KeyLines, dotted
from app.bridge.lines import Path as KeyPath
from app.bridge.topics import TopicPattern, TopicTemplate, check_topic_value, validate_publish_topic
from app.bridge.yaml_file import YamlProblem, read_yaml

if TYPE_CHECKING:
    from app.client import ResonanceClient

#: the units a crack reading may come in (Source.convert turns them into metres)
CRACK_UNITS = ("m", "mm")
#: the units of a load source, and the load kind of the service each gives
LOAD_UNITS: dict[str, str] = {"MPa": "delta_sigma_mpa", "N": "delta_p_n", "kN": "delta_p_n"}
#: the load kinds each geometry takes (the service's rule, docs/duty.md)
GEOMETRY_LOADS: dict[str, tuple[str, ...]] = {"infinite_plate": ("delta_sigma_mpa",), "ct": ("delta_p_n",),
                                              "mt": ("delta_p_n", "delta_sigma_mpa")}
_COMPONENT_ID = re.compile(r"^[A-Za-z0-9_.:-]{1,64}$")
_ENV_REF = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::-([^}]*))?\}")
_FIELD_PATH = re.compile(r"^[^.\s]+(\.[^.\s]+)*$")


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
    kind: Literal["crack", "load"] = "crack"
    #: where the number is: a payload field, a metric; an OPC UA source reads its node's value
    value: str | None = None
    unit: str
    sigma: str | None = None
    stress_ratio: str | None = None
    cycles: str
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
    kind: Literal["crack", "load"]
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


# --- reading and checking the file ------------------------------------------------------------------

def load_mapping(path: Path, environ: dict[str, str] | None = None) -> Mapping:
    """The mapping at ``path``, or a :class:`MappingError` naming every problem with its line.

    String values may name environment variables, ``${NAME}`` or ``${NAME:-default}`` (the default
    when it is unset or empty).
    """
    env = dict(os.environ) if environ is None else environ
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MappingError([Problem(path, None, (), f"cannot read the mapping: {exc.strerror or exc}")]) from None
    except UnicodeDecodeError as exc:
        raise MappingError([Problem(path, None, (), f"the mapping is not UTF-8 text: {exc}")]) from None
    data, lines = _read_text(path, text)
    problems: list[Problem] = []

    def problem(where: KeyPath, message: str) -> None:
        problems.append(Problem(path, lines.line_of(where), where, message))

    data = _substitute(data, (), env, problem)
    try:
        parsed = MappingFile.model_validate(data)
    except ValidationError as exc:
        for error in exc.errors():
            where = tuple(error["loc"])
            problem(where, _explain(error, data))
        _check_parts(data, env, problem)
        raise MappingError(_in_order(problems)) from None

    broker = _broker(parsed.broker, env, problem)
    service_url, service_key = _service(parsed.service, env, problem)
    listen = _listen(parsed.http.listen, problem)
    try:
        validate_publish_topic(parsed.dead_letter.topic)
    except ValueError as exc:
        problem(("dead_letter", "topic"), str(exc))
    sources = _sources(list(enumerate(parsed.sources)), problem)
    for source in sources:
        if source.pattern is not None and source.pattern.match(parsed.dead_letter.topic) is not None:
            problem(("sources", source.index, "topic"),
                    f"{source.pattern.text!r} matches the dead-letter topic {parsed.dead_letter.topic!r}: "
                    "the bridge would read its own dead letters")
    publish = _publish(parsed.publish, sources, parsed.dead_letter.topic, problem)
    _opcua(parsed.opcua, sources, problem)
    if problems:
        raise MappingError(_in_order(problems))
    return Mapping(path, broker, parsed.service, service_url, service_key, parsed.queue, parsed.dead_letter,
                   listen, tuple(sources), lines, publish, parsed.opcua)


def _read_text(path: Path, text: str) -> tuple[Any, KeyLines]:
    """The document and the lines of its keys: YAML for a ``.yaml``/``.yml`` file, else TOML."""
    if path.suffix.lower() in YAML_SUFFIXES:
        try:
            return read_yaml(text)
        except YamlProblem as exc:
            raise MappingError([Problem(path, exc.line, (), exc.message)]) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        found = re.search(r"\(at line (\d+), column \d+\)", str(exc))
        line = int(found.group(1)) if found else None
        message = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(exc)) if found else str(exc)
        raise MappingError([Problem(path, line, (), f"not valid TOML: {message}")]) from None
    return data, KeyLines(text)


def _check_parts(data: Any, env: dict[str, str], problem: Any) -> None:
    """After the schema refused the file: the further checks of the tables and sources that do read,
    so that every problem is reported in one go."""
    if not isinstance(data, dict):
        return
    try:
        _broker(BrokerSettings.model_validate(data.get("broker")), env, problem)
    except ValidationError:
        pass
    try:
        _service(ServiceSettings.model_validate(data.get("service", {})), env, problem)
    except ValidationError:
        pass
    try:
        _listen(HttpSettings.model_validate(data.get("http", {})).listen, problem)
    except ValidationError:
        pass
    raw = data.get("sources")
    sources: list[Source] = []
    if isinstance(raw, list):
        readable = []
        for i, item in enumerate(raw):
            try:
                readable.append((i, SourceSettings.model_validate(item)))
            except ValidationError:
                pass
        sources = _sources(readable, problem)
    if isinstance(data.get("publish"), dict):
        try:
            publish = PublishSettings.model_validate(data["publish"])
        except ValidationError:
            return
        _publish(publish, sources, str((data.get("dead_letter") or {}).get("topic", "")), problem)


def _in_order(problems: list[Problem]) -> list[Problem]:
    return sorted(problems, key=lambda p: (p.line is None, p.line or 0))


def _substitute(value: Any, where: KeyPath, env: dict[str, str], problem: Any) -> Any:
    if isinstance(value, dict):
        return {k: _substitute(v, (*where, k), env, problem) for k, v in value.items()}
    if isinstance(value, list):
        return [_substitute(v, (*where, i), env, problem) for i, v in enumerate(value)]
    if not isinstance(value, str) or "${" not in value:
        return value

    def one(found: re.Match[str]) -> str:
        name, default = found.group(1), found.group(2)
        given = env.get(name, "")
        if given:
            return given
        if default is not None:
            return default
        problem(where, f"the environment variable {name} is not set (write ${{{name}:-default}} for a default)")
        return ""

    return _ENV_REF.sub(one, value)


def _explain(error: Any, data: Any) -> str:
    kind, loc = error["type"], error["loc"]
    if kind == "missing":
        return "is missing"
    if kind == "extra_forbidden":
        known = _known_keys(loc[:-1])
        close = difflib.get_close_matches(str(loc[-1]), known, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else f" (known: {', '.join(known)})" if known else ""
        return f"unknown key{hint}"
    return str(error["msg"])


def _known_keys(parent: Sequence[Any]) -> list[str]:
    model: Any = MappingFile
    for part in parent:
        if isinstance(part, int):
            continue
        info = model.model_fields.get(part)
        if info is None:
            return []
        annotation = info.annotation
        args = getattr(annotation, "__args__", ())
        model = next((a for a in (annotation, *args) if isinstance(a, type) and issubclass(a, BaseModel)), None)
        if model is None:
            return []
    return list(model.model_fields)


def _secret(table: str, literal: str | None, env_name: str | None, file_name: str | None, names: tuple[str, str, str],
            env: dict[str, str], problem: Any) -> str | None:
    given = [n for n, v in zip(names, (literal, env_name, file_name), strict=True) if v is not None]
    if len(given) > 1:
        problem((table, given[1]), f"give one of {', '.join(names)}, not {' and '.join(given)}")
        return None
    if literal is not None:
        return literal or None  # an empty key (``key = "${RESONANCE_API_KEY:-}"``): none
    if env_name is not None:
        value = env.get(env_name)
        if not value:
            problem((table, names[1]), f"the environment variable {env_name} is not set")
        return value or None
    if file_name is not None:
        try:
            return Path(file_name).read_text(encoding="utf-8").strip() or None
        except OSError as exc:
            problem((table, names[2]), f"cannot read {file_name}: {exc.strerror or exc}")
    return None


def _broker(settings: BrokerSettings, env: dict[str, str], problem: Any) -> Broker:
    host, port, tls = "", 0, False
    try:
        parts = urlsplit(settings.url)
        scheme = parts.scheme.lower()
        if scheme not in ("mqtt", "mqtts"):
            raise ValueError(f"the broker's URL starts with mqtt:// or mqtts://, not {settings.url!r}")
        if parts.username or parts.password:
            raise ValueError("no user or password in the URL: use username and password_env or password_file")
        if parts.path not in ("", "/") or parts.query or parts.fragment:
            raise ValueError(f"the broker's URL names a host and port only, not {settings.url!r}")
        if not parts.hostname:
            raise ValueError(f"no host in the broker's URL {settings.url!r}")
        tls = scheme == "mqtts"
        host, port = parts.hostname, parts.port or (8883 if tls else 1883)
    except ValueError as exc:
        problem(("broker", "url"), str(exc))
    password = _secret("broker", None, settings.password_env, settings.password_file,
                       ("password", "password_env", "password_file"), env, problem)
    if password is not None and settings.username is None:
        problem(("broker", "username"), "a password needs a username")
    if settings.ca_file is not None and not tls:
        problem(("broker", "ca_file"), "ca_file is for an mqtts:// broker")
    if settings.reconnect_min_s > settings.reconnect_max_s:
        problem(("broker", "reconnect_min_s"), "must not exceed reconnect_max_s")
    return Broker(host, port, tls, settings, password)


def _service(settings: ServiceSettings, env: dict[str, str], problem: Any) -> tuple[str, str | None]:
    from app.client import normalise_url

    url = settings.url
    try:
        url = normalise_url(settings.url)
    except ValueError as exc:
        problem(("service", "url"), str(exc))
    key = _secret("service", settings.key, settings.key_env, settings.key_file, ("key", "key_env", "key_file"),
                  env, problem)
    return url, key


def _listen(text: str, problem: Any) -> tuple[str, int] | None:
    if not text:
        return None
    found = re.match(r"^(\[[0-9A-Fa-f:.]+\]|[^:\[\]]+):(\d{1,5})$", text)
    if not found or int(found.group(2)) > 65535:
        problem(("http", "listen"), f"write host:port (e.g. 127.0.0.1:9108), or \"\" for none, not {text!r}")
        return None
    return found.group(1).strip("[]"), int(found.group(2))


def _field_path(text: str | None, where: KeyPath, problem: Any) -> tuple[str, ...] | None:
    if text is None:
        return None
    if not _FIELD_PATH.match(text):
        problem(where, f"{text!r} is not a field of the payload: a key, or keys joined by dots (data.crack_mm)")
        return None
    return tuple(text.split("."))


def _sources(settings: Sequence[tuple[int, SourceSettings]], problem: Any) -> list[Source]:
    sources: list[Source] = []
    names: dict[str, int] = {}
    feeding: dict[tuple[str, str, str], int] = {}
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
            if s.timestamp is None:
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
            if not _COMPONENT_ID.match(s.component):
                problem((*at, "component"), f"{s.component!r} is not a component id (letters, digits, _ . : -)")
            if s.components is not None:
                problem((*at, "components"), "components lists what a topic capture may name; "
                        "this source names its component")
            components = (s.component,)
        for k, c in enumerate(components):
            if not _COMPONENT_ID.match(c):
                problem((*at, "components", k), f"{c!r} is not a component id (letters, digits, _ . : -)")
        if s.kind == "crack":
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
            value, cycles, stamp, sigma, ratio = (s.opcua,), (s.cycles,), (), None, None
        elif address is not None:  # metric names, whole: they may hold '/', '.' and spaces
            value, cycles, stamp = (s.value or "",), (s.cycles,), ()
            sigma = (s.sigma,) if s.sigma is not None else None
            ratio = (s.stress_ratio,) if s.stress_ratio is not None else None
        else:
            value = _field_path(s.value, (*at, "value"), problem)
            cycles = _field_path(s.cycles, (*at, "cycles"), problem)
            stamp = _field_path(s.timestamp, (*at, "timestamp"), problem)
            sigma = _field_path(s.sigma, (*at, "sigma"), problem)
            ratio = _field_path(s.stress_ratio, (*at, "stress_ratio"), problem)
        for c in components:
            key = (s.asset, c, s.kind)
            if key in feeding:
                j = feeding[key]
                what = "crack readings" if s.kind == "crack" else "load records"
                problem((*at, "components" if capture else "component"),
                        f"component {c!r} of asset {s.asset} already takes its {what} from sources[{j}] "
                        f"({name_of[j]}); one source per component and kind")
            else:
                feeding[key] = i
        if value is None or cycles is None or stamp is None:
            continue
        unit: Literal["s", "ms"] = "ms" if address is not None else s.timestamp_unit or "s"
        sources.append(Source(i, name, pattern, s.asset, None if capture else s.component, capture, components,
                              s.kind, value, s.unit, sigma, ratio, cycles, stamp, unit, address, s.opcua is not None))
    return sources


def _opcua_fields(s: SourceSettings, at: KeyPath, problem: Any) -> bool:
    """An OPC UA source: its node ids (``opcua`` the value's, ``cycles`` the cycle counter's) read as
    OPC UA writes them, and the keys it does not take; ``False`` when it cannot be used."""
    ok = True
    for key in ("timestamp", "timestamp_unit"):
        if getattr(s, key) is not None:
            problem((*at, key), f"an OPC UA source takes each reading's time from its value's source timestamp: "
                                f"leave {key} out")
            ok = False
    for key in ("sigma", "stress_ratio"):
        if getattr(s, key) is not None:
            problem((*at, key), f"an OPC UA source takes no {key} (one node's value is one reading's value)")
            ok = False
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


def _opcua(settings: OpcUaSettings | None, sources: Sequence[Source], problem: Any) -> None:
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
    for key in ("timestamp", "timestamp_unit"):
        if getattr(s, key) is not None:
            problem((*at, key), f"a Sparkplug B source takes each reading's time from its metric's timestamp "
                                f"(else the payload's): leave {key} out")
            ok = False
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


def _publish(settings: PublishSettings | None, sources: Sequence[Source], dead_letter: str,
             problem: Any) -> Publish | None:
    """The ``[publish]`` table's templates, checked: known placeholders only, a tenant when a topic
    names it, no two components' RUL on one topic, and no topic the bridge itself reads."""
    if settings is None:
        return None
    if settings.rul is None and settings.events is None and settings.opcua is None:
        problem(("publish",), "[publish] names what to publish: a [publish.rul] table, a [publish.events] "
                              "table, a [publish.opcua] table, or more (leave [publish] out to publish nothing)")
        return None
    if settings.opcua is not None and not re.match(r"^opc\.tcp://[^/:\s]+(:\d{1,5})?(/\S*)?$",
                                                   settings.opcua.endpoint):
        problem(("publish", "opcua", "endpoint"), f"{settings.opcua.endpoint!r} is not an OPC UA endpoint: write "
                                                  "opc.tcp://host:port/path/")
    templates: dict[str, TopicTemplate | None] = {"rul": None, "events": None}
    for part, table, allowed in (("rul", settings.rul, RUL_PLACEHOLDERS), ("events", settings.events,
                                                                            EVENT_PLACEHOLDERS)):
        if table is None:
            continue
        try:
            templates[part] = TopicTemplate.parse(table.topic, allowed)
        except ValueError as exc:
            problem(("publish", part, "topic"), str(exc))
    named = [part for part, t in templates.items() if t is not None and "tenant" in t.names]
    tenant = settings.tenant or ""
    if settings.tenant is None and named:
        problem(("publish", "tenant"), f"is missing: publish.{named[0]}.topic names {{tenant}}; give the tenant "
                                       "the service's key belongs to (\"default\" for a service without keys)")
    elif settings.tenant is not None:
        try:
            check_topic_value("tenant", settings.tenant)
        except ValueError as exc:
            problem(("publish", "tenant"), str(exc))
    pairs = list(dict.fromkeys((s.asset, c) for s in sources for c in s.components))
    rul, events = templates["rul"], templates["events"]
    seen: dict[str, tuple[str, str]] = {}
    clash = False
    looped: set[str] = set()  # the parts whose topic was found to loop back, reported once
    for asset, component in pairs:
        values = {"tenant": tenant or "t", "asset": asset, "component": component}
        topics: list[tuple[str, str]] = []
        if rul is not None:
            topic = rul.render(values)
            other = seen.setdefault(topic, (asset, component))
            if other != (asset, component) and not clash:
                clash = True
                problem(("publish", "rul", "topic"),
                        f"{rul.text!r} gives the one topic {topic!r} to component {other[1]!r} of asset {other[0]} "
                        f"and to {component!r} of {asset}: the retained summary of one would replace the other's; "
                        "name {asset} and {component} in it")
            topics.append(("rul", topic))
        if events is not None:
            topics += [("events", events.render({**values, "type": kind})) for kind in ("raised", "cleared")]
        for part, topic in topics:
            if part in looped:
                continue
            if topic == dead_letter:
                looped.add(part)
                problem(("publish", part, "topic"), f"{topic!r} is the dead-letter topic")
            reader = next((src for src in sources if src.pattern is not None and src.pattern.match(topic) is not None),
                          None)
            if reader is not None and reader.pattern is not None and part not in looped:
                looped.add(part)
                problem(("publish", part, "topic"),
                        f"the topic {topic!r} is matched by sources[{reader.index}].topic {reader.pattern.text!r}: "
                        "the bridge would read its own results as readings")
    if rul is not None and events is not None and rul.text == events.text:
        problem(("publish", "events", "topic"), "the alert events need a topic of their own, not the RUL summaries'")
    return Publish(tenant, settings.timeout_s, settings.rul, templates["rul"], settings.events, templates["events"],
                   frozenset(s.asset for s in sources), settings.opcua, tuple(pairs))


# --- the service's side -----------------------------------------------------------------------------------

def check_against_service(mapping: Mapping, client: ResonanceClient) -> list[Problem]:
    """The problems of the mapping the service shows: an asset it does not hold, a component the
    asset does not have, a load unit its geometry does not take. Errors other than a 404 (the
    service unreachable, a refused key) are raised."""
    from app.client import ResonanceError

    problems: list[Problem] = []
    assets: dict[str, Any] = {}
    for source in mapping.sources:
        at: KeyPath = ("sources", source.index)
        if source.asset not in assets:
            try:
                assets[source.asset] = client.read_asset(source.asset)
            except ResonanceError as exc:
                if exc.status not in (404, 422):
                    raise
                assets[source.asset] = None
        asset = assets[source.asset]
        if asset is None:
            problems.append(mapping.where((*at, "asset"), f"the service at {mapping.service_url} holds no asset "
                                                           f"{source.asset!r} (for this key's tenant)"))
            continue
        by_id = {c.id: c for c in asset.components}
        for k, c in enumerate(source.components):
            component = by_id.get(c)
            where: KeyPath = (*at, "component") if source.capture is None else (*at, "components", k)
            if component is None:
                problems.append(mapping.where(where, f"asset {source.asset} ({asset.name}) has no component {c!r}; "
                                                     f"it has {', '.join(sorted(by_id))}"))
                continue
            if source.kind == "load":
                geometry = str((component.model.get("geometry") or {}).get("type", ""))
                takes = GEOMETRY_LOADS.get(geometry)
                if takes is not None and source.load_kind not in takes:
                    units = [u for u, k2 in LOAD_UNITS.items() if k2 in takes]
                    problems.append(mapping.where((*at, "unit"), f"component {c!r} has a {geometry!r} geometry, whose "
                                                                 f"load is {' or '.join(takes)} (unit "
                                                                 f"{' or '.join(units)}), not {source.unit}"))
    return _in_order(problems)


def describe(problems: Iterable[Problem]) -> str:
    return "\n".join(str(p) for p in problems)
