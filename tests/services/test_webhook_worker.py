"""The delivery thread's loop (app.services.webhooks.DeliveryWorker): how it logs a failure that lasts."""

from __future__ import annotations

import itertools
import logging

from app.services.webhooks import DeliveryWorker


class _Flaky(DeliveryWorker):
    """A worker whose rounds fail ``failures`` times, then succeed once and stop the loop."""

    def __init__(self, failures: int) -> None:
        super().__init__(factory=None, poll_s=0.0)  # type: ignore[arg-type]  # round() never opens a session
        self.failures = failures
        self.rounds = 0

    def round(self) -> int:
        self.rounds += 1
        if self.rounds <= self.failures:
            raise ConnectionError("database is down\nsecond line of detail")
        self._stop.set()
        return 1


def test_a_lasting_failure_is_logged_once_with_its_traceback_then_paced_then_its_end(caplog):
    worker = _Flaky(failures=6)
    worker.REPEAT_LOG_S = 2.5
    ticks = itertools.count(1)
    worker.clock = lambda: float(next(ticks))  # one second per reading of the clock
    with caplog.at_level(logging.INFO, logger="app.services.webhooks"):
        worker._run()  # in this thread: the loop ends when the seventh round succeeds
    records = [r for r in caplog.records if r.name == "app.services.webhooks"]
    assert worker.rounds == 7
    # failures at t = 1..6: the first logs its traceback, t = 4 is 3 s after it (≥ 2.5), the rest are quiet
    assert [(r.levelno, r.exc_info is not None) for r in records] == [
        (logging.ERROR, True), (logging.WARNING, False), (logging.INFO, False)]
    assert records[1].getMessage() == "webhook delivery still failing after 3 s: ConnectionError: database is down"
    assert records[2].getMessage() == "webhook delivery recovered after 6 s"


def test_a_single_failure_is_logged_with_its_traceback_and_its_recovery(caplog):
    worker = _Flaky(failures=1)
    with caplog.at_level(logging.INFO, logger="app.services.webhooks"):
        worker._run()
    levels = [r.levelno for r in caplog.records if r.name == "app.services.webhooks"]
    assert levels == [logging.ERROR, logging.INFO]
