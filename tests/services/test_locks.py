"""Per-asset locks (one holder per key, keys independent, no leak) and the fair compute turn."""

from __future__ import annotations

import threading
import time

from app.services.locks import FairLock, KeyedLocks


def test_same_key_is_exclusive_and_other_keys_are_not():
    locks = KeyedLocks()
    inside: list[str] = []
    overlap: list[tuple[str, str]] = []

    def work(key: str, tag: str) -> None:
        with locks.hold(key):
            for other in list(inside):
                overlap.append((other, tag))
            inside.append(tag)
            time.sleep(0.02)
            inside.remove(tag)

    threads = [threading.Thread(target=work, args=("a", f"a{i}")) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert overlap == [], "two holders of the same key overlapped"

    started = threading.Event()
    release = threading.Event()
    acquired_b = threading.Event()

    def hold_a() -> None:
        with locks.hold("a"):
            started.set()
            release.wait(5)

    def take_b() -> None:
        with locks.hold("b"):
            acquired_b.set()

    holder = threading.Thread(target=hold_a)
    holder.start()
    assert started.wait(5)
    other = threading.Thread(target=take_b)
    other.start()
    assert acquired_b.wait(2), "a different key was blocked"
    release.set()
    holder.join()
    other.join()


def test_locks_are_dropped_when_unused():
    locks = KeyedLocks()
    for key in ("x", "y", "z"):
        with locks.hold(key):
            assert len(locks) >= 1
    assert len(locks) == 0


def test_the_fair_lock_is_exclusive():
    lock, inside, most = FairLock(), [0], [0]
    guard = threading.Lock()

    def work() -> None:
        for _ in range(200):
            with lock:
                with guard:
                    inside[0] += 1
                    most[0] = max(most[0], inside[0])
                time.sleep(0)
                with guard:
                    inside[0] -= 1

    threads = [threading.Thread(target=work) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert most[0] == 1 and inside[0] == 0


def test_the_fair_lock_serves_waiters_in_arrival_order_and_starves_nobody():
    lock = FairLock()
    order: list[str] = []

    def waiter(name: str) -> None:
        with lock:
            order.append(name)

    lock.__enter__()
    threads = []
    for name in ("first", "second", "third"):
        t = threading.Thread(target=waiter, args=(name,))
        t.start()
        while len(lock._waiters) < len(threads) + 1:  # it has queued behind the holder
            time.sleep(0.001)
        threads.append(t)
    lock.__exit__()
    # The releasing thread asks again at once; it must queue behind the three waiters.
    with lock:
        order.append("again")
    for t in threads:
        t.join(10)
    assert order == ["first", "second", "third", "again"]
    with lock:  # free again, taken without waiting
        assert lock._held
    assert not lock._held and not lock._waiters
