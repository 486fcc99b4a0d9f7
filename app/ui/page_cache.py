"""Rendered system pages, kept per stored revision so a page is laid out once per worker.

A revision of a system is never changed once stored (SPEC §8.1: a change is the next revision),
so its page is rendered once and kept under a key that names it: the system's id and the
revision's number, with the drawing limits in force and whether a later revision exists (the
page marks what that one removes); app.ui.routes builds the key. The cache is a
least-recently-used map bounded by entries and by characters, so a worker never holds more
than :data:`MAX_CHARACTERS` of pages.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Hashable

MAX_ENTRIES = 64
MAX_CHARACTERS = 32 * 1024 * 1024


class PageCache:
    """Thread-safe LRU of rendered HTML, bounded by ``max_entries`` and ``max_characters``."""

    def __init__(self, max_entries: int = MAX_ENTRIES, max_characters: int = MAX_CHARACTERS) -> None:
        if max_entries < 0 or max_characters < 0:
            raise ValueError("cache bounds must be non-negative")
        self.max_entries, self.max_characters = max_entries, max_characters
        self._pages: OrderedDict[Hashable, str] = OrderedDict()
        self._characters = 0
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._pages)

    def get(self, key: Hashable) -> str | None:
        """The page kept under ``key`` (now the most recently used), or None."""
        with self._lock:
            page = self._pages.get(key)
            if page is not None:
                self._pages.move_to_end(key)
            return page

    def put(self, key: Hashable, page: str) -> None:
        """Keep ``page`` under ``key``, dropping the least recently used past the bounds; a page
        larger than the whole cache is not kept."""
        if len(page) > self.max_characters or self.max_entries == 0:
            return
        with self._lock:
            old = self._pages.pop(key, None)
            self._characters -= len(old) if old is not None else 0
            self._pages[key] = page
            self._characters += len(page)
            while len(self._pages) > self.max_entries or self._characters > self.max_characters:
                _, evicted = self._pages.popitem(last=False)
                self._characters -= len(evicted)

    def clear(self) -> None:
        with self._lock:
            self._pages.clear()
            self._characters = 0
