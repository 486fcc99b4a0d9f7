"""Group commit: concurrent jobs share one transaction, each gets its own outcome.

Queueing is forced, never left to timing: the first submitter (the leader of
round one) blocks inside its write on an event until every other submitter is
queued behind it (read from the committer's queue), so round two carries all
of them in one shared transaction.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from sqlalchemy import Engine, text
from sqlalchemy.engine import Connection

from app.db.group_commit import MAX_BATCH, GroupCommitter, group_committer
from app.db.session import committer_for, make_engine

WAIT = 10.0


@pytest.fixture
def engine(tmp_path: Path) -> Iterator[Engine]:
    eng = make_engine(f"sqlite:///{tmp_path / 'gc.db'}")
    with eng.begin() as conn:
        # No key: a write applied twice would show up as two rows.
        conn.execute(text("CREATE TABLE rows (k INTEGER NOT NULL, tag TEXT)"))
    yield eng
    eng.dispose()


def _insert(conn: Connection, k: int) -> None:
    conn.execute(text("INSERT INTO rows (k, tag) VALUES (:k, 'x')"), {"k": k})


def _stored(engine: Engine) -> list[int]:
    """Keys in insertion order (rowid), duplicates included."""
    with engine.connect() as conn:
        return [r.k for r in conn.execute(text("SELECT k FROM rows ORDER BY rowid"))]


def _wait_queued(committer: GroupCommitter, n: int) -> None:
    deadline = time.monotonic() + WAIT
    while len(committer._queue) < n:  # white box: the jobs waiting for (or in) a round
        if time.monotonic() > deadline:
            raise AssertionError(f"only {len(committer._queue)} of {n} jobs queued")
        time.sleep(0.002)


class Round:
    """Submit jobs from threads; job 0 holds round one open until :meth:`release`."""

    def __init__(self, committer: GroupCommitter, engine: Engine) -> None:
        self.committer = committer
        self.engine = engine
        self.results: dict[int, tuple[str, object]] = {}
        self.visible_after_return: dict[int, int] = {}
        self.threads: list[threading.Thread] = []
        self._inside = threading.Event()
        self._release = threading.Event()

        def leader(conn: Connection) -> bool:
            _insert(conn, 0)
            self._inside.set()
            if not self._release.wait(WAIT):
                raise AssertionError("never released")
            return True

        self._spawn(0, leader)
        assert self._inside.wait(WAIT)

    def _spawn(self, key: int, write: Callable[[Connection], bool]) -> None:
        def run() -> None:
            try:
                ok = self.committer.submit(write)
            except BaseException as exc:  # noqa: BLE001 - recorded for the test's thread
                self.results[key] = ("raised", exc)
                return
            self.results[key] = ("returned", ok)
            # Acknowledged means committed: a fresh connection already sees the row.
            with self.engine.connect() as conn:
                self.visible_after_return[key] = conn.execute(
                    text("SELECT count(*) FROM rows WHERE k = :k"), {"k": key}).scalar_one()

        thread = threading.Thread(target=run, daemon=True)
        self.threads.append(thread)
        thread.start()

    def queue(self, key: int, write: Callable[[Connection], bool]) -> None:
        """Submit and wait until the job is queued, so queue order is submission order."""
        self._spawn(key, write)
        _wait_queued(self.committer, len(self.threads))

    def finish(self) -> None:
        self._release.set()
        for thread in self.threads:
            thread.join(WAIT)
            assert not thread.is_alive(), "a submitter never returned"


def _plain(k: int, seen: list | None = None) -> Callable[[Connection], bool]:
    def write(conn: Connection) -> bool:
        if seen is not None:
            seen.append((k, threading.get_ident(), id(conn)))
        _insert(conn, k)
        return True
    return write


def test_queued_jobs_share_one_transaction_and_each_row_is_written_once(engine):
    committer = GroupCommitter(engine)
    rnd = Round(committer, engine)
    seen: list[tuple[int, int, int]] = []
    followers = list(range(1, 20))
    for k in followers:
        rnd.queue(k, _plain(k, seen))
    rnd.finish()

    assert rnd.results == {k: ("returned", True) for k in [0, *followers]}
    assert _stored(engine) == [0, *followers], "not every job's row exactly once, in queue order"
    assert rnd.visible_after_return == {k: 1 for k in [0, *followers]}
    # Round one carried the leader alone, round two all 19 followers.
    assert (committer.transactions, committer.jobs) == (2, 20)
    assert committer.transactions < committer.jobs
    assert len({thread for _, thread, _ in seen}) == 1, "followers' writes ran in several threads"
    assert len({conn for _, _, conn in seen}) == 1, "followers' writes used several connections"
    assert [k for k, _, _ in seen] == followers


def test_a_round_carries_at_most_max_batch_jobs(engine):
    committer = GroupCommitter(engine)
    rnd = Round(committer, engine)
    followers = list(range(1, MAX_BATCH + 6))
    for k in followers:
        rnd.queue(k, _plain(k))
    rnd.finish()
    assert all(r == ("returned", True) for r in rnd.results.values()) and len(rnd.results) == MAX_BATCH + 6
    assert _stored(engine) == [0, *followers]
    # leader alone, then MAX_BATCH followers, then the 5 left over
    assert (committer.transactions, committer.jobs) == (3, MAX_BATCH + 6)


def test_jobs_queued_while_the_leader_waits_for_the_write_turn_join_its_round(engine):
    """The round's jobs are taken once its leader holds the turn, not when it starts waiting."""
    turns: list[int] = []
    waiting, let_in = threading.Event(), threading.Event()

    class Turn:
        def __enter__(self) -> None:
            turns.append(1)
            if len(turns) == 2:  # round two's leader waits here, as for another process's writer
                waiting.set()
                if not let_in.wait(WAIT):
                    raise AssertionError("never let in")

        def __exit__(self, *exc: object) -> None:
            return None

    committer = GroupCommitter(engine, turn=Turn)
    rnd = Round(committer, engine)
    rnd.queue(1, _plain(1))
    rnd._release.set()  # round one ends; job 1 leads round two and waits for the turn
    assert waiting.wait(WAIT)
    for k in (2, 3):  # behind job 1, the only job left queued
        rnd._spawn(k, _plain(k))
        _wait_queued(committer, k)
    let_in.set()
    rnd.finish()
    assert rnd.results == {k: ("returned", True) for k in range(4)}
    assert _stored(engine) == [0, 1, 2, 3]
    assert rnd.visible_after_return == {k: 1 for k in range(4)}
    # round one: the leader alone; round two: job 1 and the two that queued during its wait
    assert (committer.transactions, committer.jobs) == (2, 4)
    assert len(turns) == 2


def test_a_job_that_declines_writes_nothing_and_the_others_commit(engine):
    committer = GroupCommitter(engine)
    rnd = Round(committer, engine)
    declined = []

    def decline(conn: Connection) -> bool:
        declined.append(conn)
        return False

    for k in range(1, 6):
        rnd.queue(k, decline if k == 3 else _plain(k))
    rnd.finish()
    assert rnd.results[3] == ("returned", False)
    assert {k: r for k, r in rnd.results.items() if k != 3} == {k: ("returned", True) for k in (0, 1, 2, 4, 5)}
    assert _stored(engine) == [0, 1, 2, 4, 5]
    assert len(declined) == 1, "a declining job was re-run although the shared transaction succeeded"
    assert (committer.transactions, committer.jobs) == (2, 6)


class Boom(Exception):
    pass


@pytest.mark.parametrize("position", [0, 2, 4], ids=["round-leader", "middle", "last"])
def test_a_job_that_raises_fails_alone(engine, position):
    committer = GroupCommitter(engine)
    rnd = Round(committer, engine)
    boom = Boom("disk says no")
    keys = list(range(1, 6))
    raiser = keys[position]
    calls: dict[int, int] = {k: 0 for k in keys}

    def counted(k: int) -> Callable[[Connection], bool]:
        def write(conn: Connection) -> bool:
            calls[k] += 1
            _insert(conn, k)
            if k == raiser:
                raise boom  # after writing: the partial write must be rolled back
            return True
        return write

    for k in keys:
        rnd.queue(k, counted(k))
    rnd.finish()

    kind, exc = rnd.results[raiser]
    assert kind == "raised" and exc is boom, "the job's own exception did not reach its submitter"
    others = [k for k in keys if k != raiser]
    assert {k: rnd.results[k] for k in [0, *others]} == {k: ("returned", True) for k in [0, *others]}
    assert _stored(engine) == [0, *others], "the failed batch was not rolled back, or a job was lost"
    assert rnd.visible_after_return == {k: 1 for k in [0, *others]}
    # Every job of the failed batch ran twice: once shared (rolled back), once alone.
    # Jobs queued after the raiser may not have run in the shared attempt.
    assert all(calls[k] == 2 for k in keys[: position + 1])
    assert all(calls[k] in (1, 2) for k in keys[position + 1:])
    assert (committer.transactions, committer.jobs) == (1 + len(others), 1 + len(others))


def test_a_job_that_raises_only_in_the_shared_transaction_succeeds_on_its_own(engine):
    committer = GroupCommitter(engine)
    rnd = Round(committer, engine)
    tries = []

    def flaky(conn: Connection) -> bool:
        tries.append(1)
        _insert(conn, 2)
        if len(tries) == 1:
            raise Boom("transient")
        return True

    rnd.queue(1, _plain(1))
    rnd.queue(2, flaky)
    rnd.queue(3, _plain(3))
    rnd.finish()
    assert rnd.results == {k: ("returned", True) for k in range(4)}
    assert _stored(engine) == [0, 1, 2, 3]
    assert len(tries) == 2


def test_one_committer_per_engine(tmp_path):
    a = make_engine(f"sqlite:///{tmp_path / 'a.db'}")
    b = make_engine(f"sqlite:///{tmp_path / 'b.db'}")
    try:
        first = group_committer(a)
        assert isinstance(first, GroupCommitter) and first.engine is a
        assert group_committer(a) is first
        assert group_committer(b) is not first and group_committer(b).engine is b
        assert group_committer(b) is group_committer(b)
    finally:
        a.dispose()
        b.dispose()


def test_committer_for_runs_the_batch_inside_the_sqlite_write_turn(tmp_path):
    from app.db import session as db_session

    path = tmp_path / "turn.db"
    eng = make_engine(f"sqlite:///{path}")
    try:
        with eng.begin() as conn:
            conn.execute(text("CREATE TABLE rows (k INTEGER NOT NULL, tag TEXT)"))
        committer = committer_for(eng)
        assert committer_for(eng) is committer
        held: list[bool] = []

        def write(cursor) -> bool:  # its jobs write with the driver's cursor
            held.append(db_session._SQLITE_WRITER.locked())
            held.append(Path(f"{path}.writer-lock").exists())
            cursor.execute("INSERT INTO rows (k, tag) VALUES (?, 'x')", (1,))
            return True

        assert committer.submit(write) is True
        assert held == [True, True]
        assert not db_session._SQLITE_WRITER.locked()
        assert _stored(eng) == [1]
    finally:
        eng.dispose()


def test_a_failing_write_turn_fails_every_job_of_the_batch_with_its_error(engine):
    failure = OSError("flock failed")
    turns: list[int] = []

    class Turn:
        def __enter__(self) -> None:
            turns.append(1)
            if len(turns) == 2:  # round two: the round leader cannot take the turn
                raise failure

        def __exit__(self, *exc: object) -> None:
            return None

    committer = GroupCommitter(engine, turn=Turn)
    rnd = Round(committer, engine)
    rnd.queue(1, _plain(1))
    rnd.queue(2, _plain(2))
    rnd.finish()
    assert rnd.results[0] == ("returned", True)
    assert rnd.results[1] == ("raised", failure)
    assert rnd.results[2] == ("raised", failure), f"job 2 got {rnd.results[2]!r}"
    assert _stored(engine) == [0]
