"""Group commit: concurrent write transactions share one commit (and one fsync).

Every applied measurement batch must be on disk before it is acknowledged, so
each one ends in a commit that waits for the disk. When several requests
finish their computation at the same moment, they need not wait for the disk
one after another: the first of them becomes the *leader*, waits for the
write turn, runs the writes of every request queued by then in one
transaction, commits once and wakes the others with their own outcome;
requests that arrive meanwhile queue for the next round. This is the group
commit of database logs (LevelDB's writer queue works the same way). Nothing
is acknowledged before its commit returns, and one job cannot spoil another:
if the shared transaction fails, the batch is rolled back and every job is run
again in a transaction of its own.

A job is a function of the transaction's handle (a Core
:class:`~sqlalchemy.engine.Connection` by default, or whatever the
committer's ``transaction`` yields, such as a DB-API cursor) that issues its
statements and returns ``True``, or returns ``False`` *before writing
anything* when it finds it must not write (e.g. a version check failed).
"""

from __future__ import annotations

import threading
import weakref
from collections import deque
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from typing import Any

from sqlalchemy import Engine

WriteFn = Callable[[Any], bool]

#: Upper bound on the jobs of one shared transaction.
MAX_BATCH = 64


class _Job:
    __slots__ = ("write", "done", "ok", "error")

    def __init__(self, write: WriteFn) -> None:
        self.write = write
        self.done = False
        self.ok = False
        self.error: BaseException | None = None


class GroupCommitter:
    """Runs write jobs of concurrent threads in shared transactions on one engine."""

    def __init__(self, engine: Engine, turn: Callable[[], AbstractContextManager[object]] | None = None,
                 transaction: Callable[[], AbstractContextManager[Any]] | None = None) -> None:
        self.engine = engine
        self._turn = turn or nullcontext
        #: Opens one committed-on-success transaction and yields the handle jobs write with.
        self._transaction = transaction or engine.begin
        self._cond = threading.Condition()
        self._queue: deque[_Job] = deque()
        #: Number of shared transactions and of jobs they carried (for tests and metrics).
        self.transactions = 0
        self.jobs = 0

    def submit(self, write: WriteFn) -> bool:
        """Run ``write`` in a committed transaction; its result once durable, or its exception."""
        job = _Job(write)
        with self._cond:
            self._queue.append(job)
            while not job.done and self._queue[0] is not job:
                self._cond.wait()
        if not job.done:
            self._lead()
        if job.error is not None:
            raise job.error
        return job.ok

    def _take_batch(self) -> list[_Job]:
        with self._cond:
            return [self._queue[i] for i in range(min(len(self._queue), MAX_BATCH))]

    def _lead(self) -> None:
        """Run one round as its leader (the head of the queue).

        The round's jobs are taken once the leader holds the write turn, not
        before: requests that finished while it waited for the turn (for a
        writer of another process) join this round instead of waiting for the
        next one, so a busy moment costs fewer commits.
        """
        batch: list[_Job] = []
        try:
            with self._turn():
                batch = self._take_batch()
                self._run(batch)
        except BaseException as exc:  # e.g. the write turn could not be taken
            batch = batch or self._take_batch()
            for queued in batch:
                if not queued.done:
                    queued.error, queued.done = exc, True
        finally:
            with self._cond:
                for _ in batch:
                    self._queue.popleft()
                self._cond.notify_all()

    def _run(self, batch: list[_Job]) -> None:
        """The batch in one transaction; if that fails, each job in a transaction of its own."""
        try:
            with self._transaction() as handle:
                results = [job.write(handle) for job in batch]
        except BaseException:
            results = None
        if results is not None:
            self.transactions += 1
            self.jobs += len(batch)
            for job, ok in zip(batch, results, strict=True):
                job.ok, job.done = bool(ok), True
            return
        for job in batch:
            try:
                with self._transaction() as handle:
                    job.ok = bool(job.write(handle))
                self.transactions += 1
                self.jobs += 1
            except BaseException as exc:  # noqa: BLE001 - handed to the job's own thread
                job.error = exc
            job.done = True


_committers: weakref.WeakKeyDictionary[Engine, GroupCommitter] = weakref.WeakKeyDictionary()
_committers_lock = threading.Lock()


def group_committer(engine: Engine, turn: Callable[[], AbstractContextManager[object]] | None = None,
                    transaction: Callable[[], AbstractContextManager[Any]] | None = None) -> GroupCommitter:
    """The process's committer for ``engine`` (created on first use)."""
    with _committers_lock:
        committer = _committers.get(engine)
        if committer is None:
            committer = _committers[engine] = GroupCommitter(engine, turn, transaction)
        return committer
