"""Per-key locks: requests for one asset are serialised inside a process while
different assets proceed in parallel. Across processes, the optimistic
version check on the asset row (see :mod:`app.services.measurements`) keeps
writers from interleaving.

The compute turn: numpy releases the GIL around every array operation, so
several request threads updating estimators at once hand the GIL back and
forth hundreds of times per update, each handoff a context switch. Measured
with 8 threads on 8 assets in one process, that doubled the CPU time of a
single-measurement request and lowered the throughput below one thread's.
Requests therefore take turns for the numeric work of each measurement
(update, summary, snapshot), first come first served, while their database
reads, writes and commits still overlap. A long batch gives the turn up after
every measurement, so it delays a short request by one measurement, not by
the batch.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Iterator
from contextlib import contextmanager


class KeyedLocks:
    """A lock per key, created on first use and dropped when nobody holds or waits for it."""

    def __init__(self) -> None:
        self._guard = threading.Lock()
        self._locks: dict[str, tuple[threading.Lock, int]] = {}

    @contextmanager
    def hold(self, key: str) -> Iterator[None]:
        with self._guard:
            lock, users = self._locks.get(key, (threading.Lock(), 0))
            self._locks[key] = (lock, users + 1)
        lock.acquire()
        try:
            yield
        finally:
            lock.release()
            with self._guard:
                lock_, users = self._locks[key]
                if users <= 1:
                    del self._locks[key]
                else:
                    self._locks[key] = (lock_, users - 1)

    def __len__(self) -> int:
        with self._guard:
            return len(self._locks)


class FairLock:
    """A lock handed to its waiters in arrival order (``threading.Lock`` is not fair:
    a thread that releases it and asks again at once usually gets it back)."""

    def __init__(self) -> None:
        self._mutex = threading.Lock()
        self._held = False
        self._waiters: deque[threading.Lock] = deque()

    def __enter__(self) -> None:
        with self._mutex:
            if not self._held:
                self._held = True
                return
            baton = threading.Lock()
            baton.acquire()
            self._waiters.append(baton)
        baton.acquire()  # released by the holder that hands the lock over

    def __exit__(self, *exc: object) -> None:
        with self._mutex:
            if self._waiters:
                self._waiters.popleft().release()  # ownership passes on; _held stays True
            else:
                self._held = False


ASSET_LOCKS = KeyedLocks()
#: One request thread at a time runs a measurement's numeric work (see the module docstring).
COMPUTE_TURN = FairLock()
