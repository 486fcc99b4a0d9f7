"""The SQLite write turn: one writer at a time across the threads of a process
(a lock) and across processes sharing the file (``flock`` on
``<database>.writer-lock``); other databases take no turn at all."""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from app.db import session as db_session
from app.db.session import make_engine, sqlite_write_turn, write_turn

REPO = Path(__file__).resolve().parents[2]
HOLD = 0.5  # how long a blocked taker must stay blocked while the turn is held elsewhere

CHILD = r"""
import sys, time
from app.db.session import make_engine, write_turn
engine = make_engine(sys.argv[1])
mode = sys.argv[2]
if mode == "hold":
    with write_turn(engine):
        print("locked", flush=True)
        sys.stdin.readline()
        print(f"releasing {time.monotonic()!r}", flush=True)
else:  # "take": wait for the parent's go, then take the turn
    sys.stdin.readline()
    print("waiting", flush=True)
    with write_turn(engine):
        print(f"acquired {time.monotonic()!r}", flush=True)
"""


def _child(url: str, mode: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", CHILD, url, mode], cwd=REPO, text=True,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _line(proc: subprocess.Popen[str]) -> str:
    line = proc.stdout.readline()
    if not line:
        proc.wait(10)
        raise AssertionError(f"child ended early: {proc.stderr.read()}")
    return line.strip()


def _reader(proc: subprocess.Popen[str]) -> tuple[list[str], threading.Event]:
    """Collect the child's next line in a thread; the event is set when it arrives."""
    lines: list[str] = []
    got = threading.Event()

    def read() -> None:
        lines.append(proc.stdout.readline().strip())
        got.set()

    threading.Thread(target=read, daemon=True).start()
    return lines, got


@pytest.fixture
def db(tmp_path: Path) -> Path:
    path = tmp_path / "turn.db"
    make_engine(f"sqlite:///{path}").dispose()
    return path


def test_a_process_waits_while_another_process_holds_the_turn(db):
    url = f"sqlite:///{db}"
    child = _child(url, "hold")
    try:
        assert _line(child) == "locked"
        assert Path(f"{db}.writer-lock").exists()
        engine = make_engine(url)
        acquired_at: list[float] = []
        got = threading.Event()

        def take() -> None:
            with write_turn(engine):
                acquired_at.append(time.monotonic())
                got.set()

        taker = threading.Thread(target=take, daemon=True)
        taker.start()
        assert not got.wait(HOLD), "took the write turn while another process held it"
        child.stdin.write("go\n")
        child.stdin.flush()
        kind, released_at = _line(child).split()
        assert kind == "releasing"
        assert got.wait(10), "never got the write turn after the other process released it"
        assert acquired_at[0] >= float(released_at)
        taker.join(10)
        engine.dispose()
    finally:
        child.kill()
        child.wait(10)


def test_another_process_waits_while_this_one_holds_the_turn(db):
    url = f"sqlite:///{db}"
    engine = make_engine(url)
    child = _child(url, "take")
    try:
        with write_turn(engine):
            assert Path(f"{db}.writer-lock").exists()
            child.stdin.write("go\n")
            child.stdin.flush()
            assert _line(child) == "waiting"
            lines, got = _reader(child)
            assert not got.wait(HOLD), f"the other process took the turn we hold: {lines}"
            released_at = time.monotonic()
        assert got.wait(10), "the other process never got the turn"
        kind, acquired_at = lines[0].split()
        assert kind == "acquired" and float(acquired_at) >= released_at
        assert child.wait(10) == 0
    finally:
        child.kill()
        child.wait(10)
        engine.dispose()


def _forked_holder(url: str, locked, release) -> None:  # runs in the forked child
    with write_turn(make_engine(url)):
        locked.set()
        release.wait(10)
    os._exit(0)


@pytest.mark.skipif(sys.platform != "linux", reason="needs fork and flock")
def test_a_forked_child_and_its_parent_take_turns(db):
    """flock belongs to the open file: a descriptor inherited through fork would let
    parent and child hold the turn together."""
    url = f"sqlite:///{db}"
    engine = make_engine(url)
    with write_turn(engine):  # the parent has taken the turn before the fork
        pass
    ctx = multiprocessing.get_context("fork")
    locked, release = ctx.Event(), ctx.Event()
    child = ctx.Process(target=_forked_holder, args=(url, locked, release))
    child.start()
    try:
        assert locked.wait(10)
        got = threading.Event()

        def take() -> None:
            with write_turn(engine):
                got.set()

        taker = threading.Thread(target=take, daemon=True)
        taker.start()
        assert not got.wait(HOLD), "parent and forked child held the write turn at once"
        release.set()
        assert got.wait(10)
        taker.join(10)
    finally:
        release.set()
        child.join(10)
        engine.dispose()


def _assert_second_thread_waits(holder, taker_bind, while_held=lambda: None) -> None:
    """While this thread holds ``holder``'s write turn a thread asking with ``taker_bind`` waits;
    it gets the turn once this one lets go."""
    got = threading.Event()

    def take() -> None:
        with write_turn(taker_bind):
            got.set()

    taker = threading.Thread(target=take, daemon=True)
    with write_turn(holder):
        while_held()
        taker.start()
        assert not got.wait(HOLD), "a second thread took the write turn while it was held"
    assert got.wait(10)
    taker.join(10)


def test_threads_of_one_process_take_turns(db):
    engine = make_engine(f"sqlite:///{db}")
    other = make_engine(f"sqlite:///{db}")
    try:
        _assert_second_thread_waits(engine, other)
    finally:
        engine.dispose()
        other.dispose()


def _postgres_like() -> SimpleNamespace:
    # No .engine attribute: reaching for the database path would raise.
    return SimpleNamespace(dialect=SimpleNamespace(name="postgresql"))


def test_other_databases_take_no_turn():
    bind = _postgres_like()
    done = threading.Event()

    def nested() -> None:
        # Re-entrant and concurrent: a real lock here would deadlock this thread.
        with write_turn(bind), write_turn(bind), sqlite_write_turn(SimpleNamespace(get_bind=lambda: bind)):
            assert not db_session._SQLITE_WRITER.locked()
            done.set()

    with write_turn(bind):
        assert not db_session._SQLITE_WRITER.locked()
        worker = threading.Thread(target=nested, daemon=True)
        worker.start()
        assert done.wait(10), "a non-SQLite write turn blocked another writer"
        worker.join(10)


@pytest.mark.parametrize("url", ["sqlite://", "sqlite:///:memory:"])
def test_in_memory_sqlite_takes_the_process_lock_only(url, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    engine = make_engine(url)

    def process_lock_held() -> None:
        assert db_session._SQLITE_WRITER.locked()

    try:
        _assert_second_thread_waits(engine, engine, process_lock_held)
        assert list(tmp_path.iterdir()) == [], "a file was created for an in-memory database"
    finally:
        engine.dispose()
