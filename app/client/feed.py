"""Where a reader of the event feed ``GET /v1/events`` stands, and how a page moves it (docs/alerts.md).

The feed answers pages of events oldest first with ``next``, the cursor to pass as ``after``
for the page after. While ``next`` is null (the last page) a reader stays at the ``after``
that gave it and polls that again, telling the events it has already seen by their ``id``;
as soon as a page names a ``next``, the reader moves there. A feed that gives every page a
cursor, the last one too, is read by the same rule: it just never stays behind.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from app.client import models as m


@dataclass(frozen=True)
class FeedCursor:
    """A reader's place in the feed: the ``after`` to poll, and the ids of the events seen at it."""

    after: str | None = None
    seen: frozenset[str] = field(default_factory=frozenset)

    def to_json(self) -> str:
        return json.dumps({"after": self.after, "seen": sorted(self.seen)})

    @classmethod
    def from_json(cls, text: str) -> FeedCursor:
        """A cursor written by :meth:`to_json` (``ValueError`` if the text is not one)."""
        data: Any = json.loads(text)
        if not isinstance(data, dict) or not (data.get("after") is None or isinstance(data.get("after"), str)):
            raise ValueError("not a feed cursor: expected {\"after\": string or null, \"seen\": [ids]}")
        seen = data.get("seen") or []
        if not isinstance(seen, list) or not all(isinstance(s, str) for s in seen):
            raise ValueError("not a feed cursor: \"seen\" must be a list of event ids")
        return cls(data["after"], frozenset(seen))


def advance(cursor: FeedCursor, page: m.AlertEventsPublic) -> tuple[FeedCursor, Sequence[m.AlertEventPublic]]:
    """The cursor after reading ``page`` (polled at ``cursor.after``) and the page's events not seen before.

    This is the one place that knows how the feed's cursor works.
    """
    new = [e for e in page.items if e.id not in cursor.seen]
    if page.next is not None and page.next != cursor.after:
        return FeedCursor(page.next), new
    return FeedCursor(cursor.after, cursor.seen | {e.id for e in page.items}), new
