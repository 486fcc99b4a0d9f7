"""Sparkplug B into readings: the host application's side of an edge node's births, data and
deaths (docs/bridge.md, "Sparkplug B").

For each edge node of the mapping the bridge keeps what its messages said, in the queue file, in
the transaction that queues the readings of those messages:

- the ``bdSeq`` of its NBIRTH and the ``seq`` of its last message (0–255, wrapping; the node's
  own messages and its devices' count together);
- per mapped device (and the node itself): online, stale (after NDEATH/DDEATH), not born yet
  (no birth seen since the node's NBIRTH), or awaiting the rebirth it was asked for; and the
  aliases of its birth (a DATA message may name its metrics by alias only);
- the digests of the messages it has read, so that a message the broker delivers again (its
  acknowledgement was not sent, or was lost) is recognised and read once.

A DATA message gives readings only from an online device. An alias no birth gave, or a ``seq``
that is not the one after the last, makes the bridge ask the edge node for a rebirth (NCMD with
``Node Control/Rebirth`` = true): an unknown alias means the aliases are out of date, so nothing
of that device is applied until its next birth; a ``seq`` gap means messages were lost on the way
(the message itself is read as usual).

Each reading's id comes from where it came from: ``spb:`` and 40 hex digits of the SHA-256 of the
group, edge node, device, metric, the NBIRTH's ``bdSeq``, the message's ``seq`` and the metric's
timestamp.
"""

from __future__ import annotations

import hashlib
import logging
import sqlite3
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import replace
from datetime import datetime, timezone
from typing import Any

from app.bridge import sparkplug_b
from app.bridge.mapping import SPARKPLUG_NAMESPACE, Source
from app.bridge.mapping import Mapping as BridgeMapping
from app.bridge.ops import BridgeMetrics
from app.bridge.readings import Reading, Rejected, make_reading
from app.bridge.sparkplug_state import (
    AWAITING,
    ONLINE,
    REBIRTH_RETRY_S,
    SEEN_KEPT,
    SEQ_MODULUS,
    STALE,
    UNBORN,
    Dropped,
    Entity,
    Node,
    SparkplugRead,
    SparkplugTopic,
    birth_aliases,
    reading_id,
    stamp_of,
)

log = logging.getLogger("app.bridge.sparkplug")


class SparkplugReader:
    """Reads the Sparkplug B messages of the mapping's edge nodes into readings, keeping each
    node's state; asks for rebirths through ``publish(topic, payload, qos)``. Used by the intake's
    thread; :meth:`health` may be called from any."""

    def __init__(self, mapping: BridgeMapping, publish: Callable[[str, bytes, int], object],
                 metrics: BridgeMetrics, conn: sqlite3.Connection, clock: Callable[[], float] = time.monotonic) -> None:
        self.sources = mapping.sparkplug_sources
        self._publish, self.metrics, self._clock = publish, metrics, clock
        self._by_entity: dict[tuple[str, str, str], list[Source]] = {}
        for s in self.sources:
            address = s.sparkplug
            if address is None:
                raise ValueError(f"source {s.name!r} is no Sparkplug B source")
            self._by_entity.setdefault((address.group, address.node, address.device or ""), []).append(s)
        self._lock = threading.Lock()
        self._nodes: dict[tuple[str, str], Node] = {}
        for grp, node, state in conn.execute("SELECT grp, node, state FROM sparkplug_nodes"):
            self._nodes[(str(grp), str(node))] = Node.from_json(str(state))
        rows = conn.execute("SELECT digest FROM sparkplug_seen ORDER BY n DESC LIMIT ?", (SEEN_KEPT,)).fetchall()
        self._seen_order: deque[str] = deque((str(r[0]) for r in reversed(rows)), maxlen=SEEN_KEPT)
        self._seen = set(self._seen_order)
        self._asked: dict[tuple[str, str], float] = {}
        for s in self.sources:
            self._show(s)

    # --- state ----------------------------------------------------------------------------------
    def _node_sources(self, grp: str, node: str) -> list[Source]:
        return [s for (g, n, _), ss in self._by_entity.items() if (g, n) == (grp, node) for s in ss]

    def _fresh_node(self, grp: str, node: str) -> Node:
        devices = {d for (g, n, d) in self._by_entity if (g, n) == (grp, node)} | {""}
        return Node(None, None, {d: Entity(since=time.time()) for d in devices})

    def _with_entities(self, node: Node, grp: str, name: str) -> Node:
        """``node`` with an entity for each device the mapping reads (one mapped since it was saved
        starts not born)."""
        missing = {d for (g, n, d) in self._by_entity if (g, n) == (grp, name)} - set(node.entities)
        if not missing:
            return node
        return replace(node, entities={**node.entities, **{d: Entity(since=time.time()) for d in missing}})

    def _set(self, node: Node, device: str, entity: Entity) -> Node:
        return replace(node, entities={**node.entities, device: entity})

    def _show(self, source: Source) -> None:
        """The stale gauge of a source, from its device's state."""
        address = source.sparkplug
        if address is None:
            return
        node = self._nodes.get((address.group, address.node))
        entity = node.entities.get(address.device or "") if node is not None else None
        self.metrics.sparkplug_stale.labels(source.name).set(1 if entity is not None and entity.status == STALE else 0)

    def health(self) -> dict[str, Any]:
        """Per source: its device, the device's status and since when, the node's bdSeq and seq."""
        with self._lock:
            nodes = dict(self._nodes)
        out: dict[str, Any] = {}
        for s in self.sources:
            address = s.sparkplug
            if address is None:
                continue
            node = nodes.get((address.group, address.node))
            entity = node.entities.get(address.device or "") if node is not None else None
            status = entity.status if entity is not None else UNBORN
            out[s.name] = {"device": str(address), "status": status,
                           "since": datetime.fromtimestamp(entity.since, timezone.utc).isoformat()
                           if entity is not None and entity.since else None,
                           "why": entity.why if entity is not None and entity.why else None,
                           "bdseq": node.bdseq if node is not None else None,
                           "seq": node.seq if node is not None else None}
        return out

    # --- reading a message -----------------------------------------------------------------------
    def handles(self, topic: str) -> bool:
        """Whether ``topic`` is one of the Sparkplug B namespace (read by this, never as JSON)."""
        return bool(self.sources) and topic.split("/", 1)[0] == SPARKPLUG_NAMESPACE

    def read(self, topic: str, payload: bytes) -> SparkplugRead:
        """One message, in the order the broker delivered it: its readings, and the node's state after."""
        parsed = SparkplugTopic.parse(topic)
        if parsed is None:
            return SparkplugRead([""])  # STATE, another namespace's shape: nothing of an edge node
        key = (parsed.group, parsed.node)
        if parsed.device is None:
            concerned = self._node_sources(*key)
        else:
            concerned = self._by_entity.get((parsed.group, parsed.node, parsed.device), [])
        names = [s.name for s in concerned] or [""]
        if parsed.kind in ("NCMD", "DCMD") or not self._node_sources(*key):
            return SparkplugRead(names)  # commands (the bridge's own rebirth requests among them)
        digest = hashlib.sha256(topic.encode() + b"\n" + payload).hexdigest()[:32]
        if digest in self._seen:
            return SparkplugRead(names, duplicate=True)
        try:
            decoded = sparkplug_b.decode(payload)
        except sparkplug_b.BadPayload as exc:
            return SparkplugRead(names, rejected=[Rejected(n, str(exc)) for n in names])
        with self._lock:
            known_node = self._nodes.get(key)
        node = self._with_entities(known_node, *key) if known_node is not None else self._fresh_node(*key)
        result = SparkplugRead(names, node_key=key, digest=digest)
        # the sources whose metrics the message carries: the device's, or the edge node's own
        readers = self._by_entity.get((parsed.group, parsed.node, parsed.device or ""), [])
        after = self._step(parsed, decoded, node, readers, result)
        if after is None:  # malformed: the state stays, the message is not remembered
            result.node_key, result.digest = None, None
            return result
        result.node_after = after
        with self._lock:
            self._nodes[key] = after
        self._remember(digest)
        for s in self._node_sources(*key):
            self._show(s)
        return result

    def _remember(self, digest: str) -> None:
        if len(self._seen_order) == self._seen_order.maxlen:
            self._seen.discard(self._seen_order[0])
        self._seen_order.append(digest)
        self._seen.add(digest)

    def _step(self, t: SparkplugTopic, p: sparkplug_b.Payload, node: Node, concerned: list[Source],
              out: SparkplugRead) -> Node | None:
        now = time.time()
        where = f"{t.group}/{t.node}" + (f"/{t.device}" if t.device is not None else "")
        if t.kind == "NBIRTH":
            bdseq = self._bdseq(p)
            known, names, types = birth_aliases(p)
            entities = {d: Entity(UNBORN, since=now, why="NBIRTH: waiting for the device's DBIRTH")
                        for d in node.entities if d}
            entities[""] = Entity(ONLINE, known, names, types, now)
            self._asked.pop((t.group, t.node), None)
            log.info("NBIRTH of %s (bdSeq %s)", where, bdseq, extra={"fields": {"sparkplug": where, "bdseq": bdseq}})
            return Node(bdseq, p.seq if p.seq is not None else 0, entities)
        if t.kind == "NDEATH":
            bdseq = self._bdseq(p)
            if node.bdseq is not None and bdseq is not None and bdseq != node.bdseq:
                log.info("an NDEATH of %s with bdSeq %s, not the live session's %s: an old will, ignored", where,
                         bdseq, node.bdseq, extra={"fields": {"sparkplug": where, "bdseq": bdseq}})
                return node
            log.warning("NDEATH of %s: its data is stale until its next birth", where,
                        extra={"fields": {"sparkplug": where, "bdseq": bdseq}})
            return Node(node.bdseq, None, {d: replace(e, status=STALE, since=now, why="NDEATH")
                                           for d, e in node.entities.items()})
        # NDATA, DBIRTH, DDATA, DDEATH: each counts in the node's seq
        if p.seq is None:
            out.rejected += [Rejected(n, f"a {t.kind} without seq") for n in out.sources]
            return None
        seq = int(p.seq)
        if seq >= SEQ_MODULUS:
            out.rejected += [Rejected(n, f"a {t.kind} with seq {seq}, not 0-255") for n in out.sources]
            return None
        if node.seq is not None and seq != (node.seq + 1) % SEQ_MODULUS:
            log.warning("a seq gap at %s: %s after %s; messages were lost, the edge node is asked for a rebirth",
                        where, seq, node.seq, extra={"fields": {"sparkplug": where, "seq": seq}})
            self._ask_rebirth(t, "seq")
        node = replace(node, seq=seq)
        device = t.device or ""
        entity = node.entities.get(device)
        if entity is None:
            return node  # a device no source reads: only its seq counts
        if t.kind == "DBIRTH":
            known, names, types = birth_aliases(p)
            return self._set(node, device, Entity(ONLINE, known, names, types, now))
        if t.kind == "DDEATH":
            log.warning("DDEATH of %s: its data is stale until its next DBIRTH", where,
                        extra={"fields": {"sparkplug": where}})
            return self._set(node, device, replace(entity, status=STALE, since=now, why="DDEATH"))
        # DATA
        if entity.status != ONLINE:
            reason = {STALE: "stale", UNBORN: "unborn", AWAITING: "awaiting_rebirth"}[entity.status]
            why = {STALE: f"{where} is stale ({entity.why}) until its next birth",
                   UNBORN: f"no birth of {where} has been seen: its aliases and session are unknown",
                   AWAITING: f"{where} awaits the rebirth asked for ({entity.why})"}[entity.status]
            self._ask_rebirth(t, reason)
            out.dropped += [Dropped(s.name, reason, f"not applied: {why}") for s in concerned]
            return node
        unknown = sorted({m.alias for m in p.metrics if m.name is None and m.alias is not None
                          and m.alias not in entity.known})
        nameless = [m for m in p.metrics if m.name is None and m.alias is None]
        if unknown or nameless:
            what = (f"the alias{'es' if len(unknown) > 1 else ''} {', '.join(map(str, unknown))}, which no birth "
                    "gave" if unknown else "a metric with neither name nor alias")
            log.warning("a %s of %s names %s; the edge node is asked for a rebirth", t.kind, where, what,
                        extra={"fields": {"sparkplug": where}})
            self._ask_rebirth(t, "alias")
            out.dropped += [Dropped(s.name, "unknown_alias", f"not applied: the {t.kind} names {what}; "
                                                              "a rebirth is asked for") for s in concerned]
            return self._set(node, device, replace(entity, status=AWAITING, since=now, why=f"{t.kind} named {what}"))
        for source in concerned:
            try:
                out.readings += self._readings(source, t, p, node, entity)
            except ValueError as exc:
                out.rejected.append(Rejected(source.name, str(exc)))
        return node

    @staticmethod
    def _bdseq(p: sparkplug_b.Payload) -> int | None:
        for m in p.metrics:
            if m.name == "bdSeq":
                try:
                    return int(sparkplug_b.number(m, sparkplug_b.INT64))
                except ValueError:
                    return None
        return None

    def _readings(self, source: Source, t: SparkplugTopic, p: sparkplug_b.Payload, node: Node,
                  entity: Entity) -> list[Reading]:
        """The readings of ``source`` in a DATA message: one per entry of its value metric, each
        with the cycles (and sigma, stress ratio) of the same timestamp, or the message's only one;
        a ``ValueError`` saying what is missing or not a number."""
        address = source.sparkplug
        if address is None:
            return []
        by_name: dict[str, list[sparkplug_b.Metric]] = {}
        for m in p.metrics:
            name = m.name if m.name is not None else entity.names.get(m.alias if m.alias is not None else -1)
            if name is not None:
                by_name.setdefault(name, []).append(m)
        metric_name = source.value[0]
        topic = f"{SPARKPLUG_NAMESPACE}/{t.group}/{t.kind}/{t.node}" + (f"/{t.device}" if t.device is not None else "")
        out = []
        for m in by_name.get(metric_name, []):
            ms = m.timestamp if m.timestamp is not None else p.timestamp
            if ms is None:
                raise ValueError(f"the metric {metric_name!r} has no timestamp, nor has the payload")
            value = self._number(m, metric_name, entity)
            cycles_metric = self._companion(by_name, source.cycles[0], ms, p)
            if cycles_metric is None:
                raise ValueError(f"the {t.kind} has {metric_name!r} but no {source.cycles[0]!r} metric of its "
                                 "timestamp (a reading's value and cycles come in one message)")
            cycles = self._number(cycles_metric, source.cycles[0], entity)
            optional: list[float | None] = []
            for names in (source.sigma, source.stress_ratio):
                found = self._companion(by_name, names[0], ms, p) if names is not None else None
                optional.append(None if found is None or found.is_null or names is None
                                else self._number(found, names[0], entity))
            rid = reading_id(address, metric_name, node.bdseq, node.seq, ms)
            component = source.component or source.components[0]
            out.append(make_reading(source, component, topic, rid, stamp_of(ms), cycles, value, sigma=optional[0],
                                    stress_ratio=optional[1]))
        return out

    @staticmethod
    def _companion(by_name: dict[str, list[sparkplug_b.Metric]], name: str, ms: int,
                   p: sparkplug_b.Payload) -> sparkplug_b.Metric | None:
        """The entry of metric ``name`` that goes with a value of timestamp ``ms``: the one of the
        same timestamp, else the message's only entry of it."""
        entries = by_name.get(name, [])
        same = [e for e in entries if (e.timestamp if e.timestamp is not None else p.timestamp) == ms]
        return same[0] if same else entries[0] if len(entries) == 1 else None

    @staticmethod
    def _number(m: sparkplug_b.Metric, name: str, entity: Entity) -> float:
        try:
            return sparkplug_b.number(m, entity.types.get(name))
        except ValueError as exc:
            raise ValueError(f"the metric {name!r} {exc}") from None

    def _ask_rebirth(self, t: SparkplugTopic, reason: str) -> None:
        """Publish NCMD ``Node Control/Rebirth`` to the edge node, unless it was asked within
        :data:`REBIRTH_RETRY_S` (its births may be on their way)."""
        key = (t.group, t.node)
        now = self._clock()
        last = self._asked.get(key)
        if last is not None and now - last < REBIRTH_RETRY_S:
            return
        self._asked[key] = now
        topic = f"{SPARKPLUG_NAMESPACE}/{t.group}/NCMD/{t.node}"
        self._publish(topic, sparkplug_b.rebirth_request(int(time.time() * 1000)), 0)
        self.metrics.sparkplug_rebirths.labels(reason).inc()
        log.info("asked %s/%s for a rebirth (%s)", t.group, t.node, reason,
                 extra={"fields": {"sparkplug": f"{t.group}/{t.node}", "reason": reason, "topic": topic}})

    # --- committing -------------------------------------------------------------------------------
    def save(self, conn: sqlite3.Connection, reads: Iterable[SparkplugRead]) -> None:
        """Write the state after ``reads`` (in the order they were read) in the caller's transaction:
        each node's latest, and the messages' digests."""
        latest: dict[tuple[str, str], Node] = {}
        digests = []
        for r in reads:
            if r.node_key is not None and r.node_after is not None:
                latest[r.node_key] = r.node_after
            if r.digest is not None:
                digests.append((r.digest,))
        if not latest and not digests:
            return
        conn.executemany("INSERT INTO sparkplug_nodes (grp, node, state) VALUES (?, ?, ?) "
                         "ON CONFLICT (grp, node) DO UPDATE SET state = excluded.state",
                         [(g, n, node.to_json()) for (g, n), node in latest.items()])
        conn.executemany("INSERT OR IGNORE INTO sparkplug_seen (digest) VALUES (?)", digests)
        conn.execute("DELETE FROM sparkplug_seen WHERE n <= (SELECT MAX(n) FROM sparkplug_seen) - ?", (SEEN_KEPT,))


__all__ = ["REBIRTH_RETRY_S", "SparkplugRead", "SparkplugReader", "SparkplugTopic", "reading_id"]
