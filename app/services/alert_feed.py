"""The event feed, open alerts and their acknowledgements (docs/alerts.md, "Events")."""

from __future__ import annotations

import re
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import AlertEvent, utcnow
from app.db.session import sqlite_write_turn
from app.schemas.alerts import AlertEventPublic, OpenAlert
from app.services.errors import Conflict, Invalid, NotFound

#: An event id as the feed's ``after``: the feed reads on after that event.
_EVENT_ID = re.compile(r"^[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}$")


def parse_cursor(session: Session, tenant: str, after: str | None) -> int:
    """The feed position ``after`` names: a position (digits), an event id of the tenant's, or the start.

    An event id the tenant has no event of is a 404, as reading that event would be.
    """
    if after is None or after == "":
        return 0
    if after.isdigit() and len(after) <= 18:
        return int(after)
    if _EVENT_ID.match(after):
        position = session.scalar(select(AlertEvent.position)
                                  .where(AlertEvent.tenant == tenant, AlertEvent.id == after))
        if position is not None:
            return int(position)
        raise NotFound(f"no event of this feed has the id {after} (after=)")
    raise Invalid.at(["query", "after"], "not a cursor of this feed: a position (digits) or an event id")


def list_events(session: Session, tenant: str, after: str | None, asset: str | None, kind: str | None,
                limit: int) -> tuple[list[AlertEvent], str, bool]:
    """One page of the feed after ``after``: its events, the cursor to read on from, and whether more wait.

    The cursor is the last event's position, or where the page started when it is empty, so a
    reader that polls with it never reads an event twice nor skips one committed in order.
    """
    start = parse_cursor(session, tenant, after)
    query = select(AlertEvent).where(AlertEvent.tenant == tenant, AlertEvent.position > start)
    if asset is not None:
        query = query.where(AlertEvent.asset_id == asset)
    if kind is not None:
        query = query.where(AlertEvent.type == kind)
    rows = list(session.scalars(query.order_by(AlertEvent.position).limit(limit + 1)).all())
    more = len(rows) > limit
    rows = rows[:limit]
    return rows, str(rows[-1].position if rows else start), more


def open_alerts(session: Session, tenant: str, asset: str | None = None) -> list[AlertEvent]:
    """The raised events still open (their rule's last live event on the component), oldest first."""
    query = select(AlertEvent).where(AlertEvent.tenant == tenant, AlertEvent.superseded_at.is_(None))
    if asset is not None:
        query = query.where(AlertEvent.asset_id == asset)
    last: dict[tuple[str, str, str], AlertEvent] = {}
    for e in session.scalars(query.order_by(AlertEvent.position)):
        last[(e.rule_id, e.asset_id, e.component_id)] = e
    return [e for e in last.values() if e.type == "raised"]


def event_public(e: AlertEvent) -> dict[str, Any]:
    acknowledged = None if e.acknowledged_at is None else {
        "at": e.acknowledged_at, "by": e.acknowledged_by, "note": e.acknowledgement_note}
    return {"id": e.id, "position": e.position, "type": e.type, "rule": e.rule_id, "asset": e.asset_id,
            "component": e.component_id, "seq": e.seq, "cycles": e.cycles, "values": e.evidence,
            "time": e.created_at, "superseded_at": e.superseded_at, "acknowledged": acknowledged}


def acknowledge(session: Session, tenant: str, key_name: str, event_id: str, note: str | None) -> AlertEvent:
    """Acknowledge the open alert ``event_id`` raised; the first acknowledgement stands.

    404 for an id that is no event of the tenant's, 409 for an event that raised no alert that
    is open now (a cleared event, or an alert cleared or re-derived since).
    """
    with sqlite_write_turn(session):  # a measurement that clears it cannot come in between
        event = session.scalar(select(AlertEvent).where(AlertEvent.tenant == tenant, AlertEvent.id == event_id))
        if event is None:
            session.rollback()
            raise NotFound(f"event {event_id!r} not found")
        if not any(e.id == event_id for e in open_alerts(session, tenant, event.asset_id)):
            why = f"a {event.type} event" if event.type != "raised" else "cleared or derived again since"
            session.rollback()
            raise Conflict(f"event {event_id} raised no alert that is open now ({why})")
        if event.acknowledged_at is None:
            event.acknowledged_at, event.acknowledged_by, event.acknowledgement_note = utcnow(), key_name, note
        session.commit()
    return event


def open_alert_public(e: AlertEvent) -> OpenAlert:
    """An open alert as the API answers it: the rule, where, and the event that opened it."""
    return OpenAlert(rule=e.rule_id, asset=e.asset_id, component=e.component_id,
                     since=AlertEventPublic(**event_public(e)))
