"""The service with two routes that hold a worker for ten minutes, for the stop tests of
``python -m app.serve`` (tests/test_serve.py): one in a worker thread, one on the event loop."""

from __future__ import annotations

import logging
import time

from app.main import create_app

HOLD_S = 600.0
log = logging.getLogger("app.holding")

app = create_app()


@app.get("/test/hold-thread")
def hold_thread() -> dict[str, str]:
    """Work in a thread, which a cancelled request cannot stop."""
    log.info("holding a thread")
    time.sleep(HOLD_S)
    return {}


@app.get("/test/hold-loop")
async def hold_loop() -> dict[str, str]:
    """Work on the event loop itself: no cancellation and no graceful shutdown can run."""
    log.info("holding the event loop")
    time.sleep(HOLD_S)  # noqa: ASYNC251 - blocking the loop is what this route is for
    return {}
