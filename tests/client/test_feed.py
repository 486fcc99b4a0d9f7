"""Reading the event feed: every event once, in order, across empty pages and restarts.

A fake feed answers ``GET /v1/events`` from a list of events with positions, by the service's
rule: every page names ``next`` (the last position read, or the ``after`` given on an empty
page) and ``more``. The reader is :func:`app.client.feed.advance`, through ``poll_events``.
(Against the service itself: tests/api/test_alerts.py.)
"""

from __future__ import annotations

import asyncio

import httpx
import pytest

from app.client import AsyncResonanceClient, FeedCursor, ResonanceClient
from app.client.feed import advance
from app.client.models import AlertEventsPublic


def _event(position: int) -> dict:
    return {"id": f"ev-{position}", "position": position, "type": "raised" if position % 2 else "cleared",
            "rule": "rule-1", "asset": "a1", "component": "c1", "seq": position, "cycles": 100.0 * position,
            "values": {"crack_mean_m": 0.02, "at_least": 0.02}, "time": "2026-12-18T10:55:14Z",
            "superseded_at": None, "acknowledged": None}


class Feed:
    """The event feed of a service, in memory."""

    def __init__(self) -> None:
        self.events: list[dict] = []
        self.afters: list[str | None] = []

    def add(self, n: int) -> None:
        start = len(self.events) + 1
        self.events += [_event(p) for p in range(start, start + n)]

    def __call__(self, request: httpx.Request) -> httpx.Response:
        after = request.url.params.get("after")
        limit = int(request.url.params["limit"])
        self.afters.append(after)
        rows = [e for e in self.events if e["seq"] > int(after or 0)][:limit + 1]
        more, rows = len(rows) > limit, rows[:limit]
        cursor = str(rows[-1]["seq"]) if rows else (after or "0")
        return httpx.Response(200, json={"items": rows, "next": cursor, "more": more})


def _read(client: ResonanceClient, cursor: FeedCursor, limit: int = 2) -> tuple[FeedCursor, list[str]]:
    """Poll until the cursor stays: the cursor and the ids read."""
    ids: list[str] = []
    while True:
        moved, events = client.poll_events(cursor, limit=limit)
        ids += [e.id for e in events]
        if moved.after == cursor.after:
            return moved, ids
        cursor = moved


def test_every_event_once_across_empty_pages_and_a_restart() -> None:
    feed = Feed()
    with ResonanceClient("http://svc", transport=httpx.MockTransport(feed)) as client:
        cursor, ids = _read(client, FeedCursor())
        assert ids == []  # an empty feed: nothing, and the cursor stays where it was
        feed.add(5)
        cursor, ids = _read(client, cursor)
        assert ids == [f"ev-{p}" for p in range(1, 6)]
        cursor, ids = _read(client, cursor)
        assert ids == []  # polled again at the end: nothing twice
        feed.add(1)
        cursor, ids = _read(client, cursor)
        assert ids == ["ev-6"]
        saved = cursor.to_json()  # the follower stops here and starts again
    feed.add(2)
    with ResonanceClient("http://svc", transport=httpx.MockTransport(feed)) as client:
        _, ids = _read(client, FeedCursor.from_json(saved))
    assert ids == ["ev-7", "ev-8"]
    assert all(after is None or after.isdigit() for after in feed.afters)


def test_the_cursor_is_the_pages_next() -> None:
    page = AlertEventsPublic.model_validate({"items": [_event(1), _event(2)], "next": "2", "more": True})
    moved, new = advance(FeedCursor(), page)
    assert (moved, [e.id for e in new]) == (FeedCursor("2"), ["ev-1", "ev-2"])
    empty = AlertEventsPublic.model_validate({"items": [], "next": "2", "more": False})
    assert advance(moved, empty) == (moved, [])


def test_a_cursor_file_that_is_not_one_is_refused() -> None:
    for text in ("[]", '{"after": 3}', "not json"):
        with pytest.raises(ValueError):
            FeedCursor.from_json(text)
    assert FeedCursor.from_json('{"after": null}') == FeedCursor()
    assert FeedCursor.from_json('{"after": "3", "seen": ["ev-1"]}') == FeedCursor("3")  # an older file


def test_the_async_client_reads_the_feed_the_same_way() -> None:
    feed = Feed()
    feed.add(3)

    async def run() -> list[str]:
        ids: list[str] = []
        async with AsyncResonanceClient("http://svc", transport=httpx.MockTransport(feed)) as client:
            cursor = FeedCursor()
            for _ in range(4):
                cursor, events = await client.poll_events(cursor, limit=2)
                ids += [e.id for e in events]
        return ids

    assert asyncio.run(run()) == ["ev-1", "ev-2", "ev-3"]
