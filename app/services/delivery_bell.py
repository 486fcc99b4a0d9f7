"""The bell of this process's webhook delivery thread.

A measurement that raises alert events writes outbox rows in its own
transaction (app.services.alert_evaluator) and rings the bell once it has committed; a
finished post rings it too, since its posting thread is free again. The
delivery dispatcher (app.services.webhooks) sleeps on it between rounds, waking
at the latest after its poll interval. Ringing is cheap and idempotent.
"""

from __future__ import annotations

import threading

_BELL = threading.Event()


def ring() -> None:
    """Wake the delivery dispatcher (outbox rows were written, a post finished, or it should stop)."""
    _BELL.set()


def wait(timeout_s: float) -> None:
    """Sleep until the bell rings or ``timeout_s`` passes, then reset it."""
    _BELL.wait(timeout_s)
    _BELL.clear()
