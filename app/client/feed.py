"""Where a reader of the event feed ``GET /v1/events`` stands, and how a page moves it (docs/alerts.md).

Every page of the feed names ``next``, the cursor to read on from: the last event's position,
or, on an empty page, the ``after`` that asked for it. ``more`` says whether further events
wait now. A reader keeps ``next`` and polls with it; it reads every event once, in order.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from app.client import models as m


@dataclass(frozen=True)
class FeedCursor:
    """A reader's place in the feed: the ``after`` to poll (None: the feed's start)."""

    after: str | None = None

    def to_json(self) -> str:
        return json.dumps({"after": self.after})

    @classmethod
    def from_json(cls, text: str) -> FeedCursor:
        """A cursor written by :meth:`to_json` (``ValueError`` if the text is not one)."""
        data: Any = json.loads(text)
        if not isinstance(data, dict) or not (data.get("after") is None or isinstance(data.get("after"), str)):
            raise ValueError("not a feed cursor: expected {\"after\": string or null}")
        return cls(data["after"])


def advance(cursor: FeedCursor, page: m.AlertEventsPublic) -> tuple[FeedCursor, Sequence[m.AlertEventPublic]]:
    """The cursor after reading ``page`` (polled at ``cursor.after``) and the page's events.

    This is the one place that knows how the feed's cursor works.
    """
    return FeedCursor(page.next), page.items
