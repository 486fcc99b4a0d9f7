"""The mapping's ``[publish]`` table checked (docs/bridge.md, *Results out*): its topic templates,
the tenant they name, topics that would mix components or loop back, the OPC UA server's endpoint.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

from app.bridge.mapping_model import Publish, Source
from app.bridge.mapping_schema import EVENT_PLACEHOLDERS, RUL_PLACEHOLDERS, PublishSettings
from app.bridge.topics import TopicTemplate, check_topic_value


def read_publish(settings: PublishSettings | None, sources: Sequence[Source], dead_letter: str,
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


