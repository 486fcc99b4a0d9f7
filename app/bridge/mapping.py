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
from collections.abc import Sequence
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from pydantic import BaseModel, ValidationError

from app.bridge.lines import KeyLines
from app.bridge.lines import Path as KeyPath
from app.bridge.mapping_model import (
    SPARKPLUG_NAMESPACE,
    YAML_SUFFIXES,
    Broker,
    Mapping,
    MappingError,
    Problem,
    Publish,
    Source,
    SparkplugAddress,
    in_order,
)
from app.bridge.mapping_publish import read_publish
from app.bridge.mapping_schema import (
    ENV_REF,
    BrokerSettings,
    EventPublishSettings,
    HttpSettings,
    MappingFile,
    OpcUaServerSettings,
    OpcUaSettings,
    PublishSettings,
    RulPublishSettings,
    ServiceSettings,
    SourceSettings,
)
from app.bridge.mapping_service import check_against_service, describe
from app.bridge.mapping_sources import check_opcua, read_sources
from app.bridge.topics import validate_publish_topic
from app.bridge.yaml_file import YamlProblem, read_yaml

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
        raise MappingError(in_order(problems)) from None

    broker = _broker(parsed.broker, env, problem)
    service_url, service_key = _service(parsed.service, env, problem)
    listen = _listen(parsed.http.listen, problem)
    try:
        validate_publish_topic(parsed.dead_letter.topic)
    except ValueError as exc:
        problem(("dead_letter", "topic"), str(exc))
    sources = read_sources(list(enumerate(parsed.sources)), problem)
    for source in sources:
        if source.pattern is not None and source.pattern.match(parsed.dead_letter.topic) is not None:
            problem(("sources", source.index, "topic"),
                    f"{source.pattern.text!r} matches the dead-letter topic {parsed.dead_letter.topic!r}: "
                    "the bridge would read its own dead letters")
    publish = read_publish(parsed.publish, sources, parsed.dead_letter.topic, problem)
    check_opcua(parsed.opcua, sources, problem)
    if problems:
        raise MappingError(in_order(problems))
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
        sources = read_sources(readable, problem)
    if isinstance(data.get("publish"), dict):
        try:
            publish = PublishSettings.model_validate(data["publish"])
        except ValidationError:
            return
        read_publish(publish, sources, str((data.get("dead_letter") or {}).get("topic", "")), problem)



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

    return ENV_REF.sub(one, value)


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


#: what the modules of the bridge import from here (the mapping's pieces live in mapping_*.py)
__all__ = ["SPARKPLUG_NAMESPACE", "Broker", "EventPublishSettings", "Mapping", "MappingError", "OpcUaServerSettings",
           "OpcUaSettings", "Problem", "Publish", "RulPublishSettings", "Source", "SparkplugAddress",
           "check_against_service", "describe", "load_mapping"]
