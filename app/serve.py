"""Serve the application on several worker processes, each new connection given to the
worker that holds the fewest (``python -m app.serve``; ``make run`` and the Docker image use
it; SPEC §5 operations, see docs/serving.md).

With ``uvicorn --workers N`` the workers share one listening socket, and whichever
worker's event loop wakes first accepts every connection waiting at that moment. Keep-alive
connections then stay where they landed, so clients that connect together often end up six
or seven of eight on one worker, which is bound to one core by its GIL while another worker
idles. Here the parent process accepts the connections and hands each one (its file
descriptor, over a Unix socket) to the worker with the fewest open connections: a
least-connections balancer inside the machine. Each worker is a uvicorn server that adopts
the connections it is given and reports, a few times a second, how many it has received and
how many are still open; the parent counts a connection it has sent but the worker has not
yet reported as open, so a burst of connections is spread evenly before any report arrives.

A worker that dies is replaced; one that dies before it ever started stops the service (a
broken configuration would fail again). SIGINT or SIGTERM stops accepting, asks every worker
to finish its requests and stop (uvicorn's graceful shutdown), and then exits. A stop is
bounded: streams end at once (they watch for it), other requests get the grace period
(``--timeout-graceful-shutdown``, :data:`app.worker_server.GRACE_S` by default) and are then cancelled, and a
worker still running :data:`app.worker_server.EXIT_MARGIN_S` later (its event loop blocked, a thread that does
not return) ends itself; the parent kills what is left after that. Where file descriptors
cannot be passed (Windows), or with one worker, uvicorn serves by itself, with the same
bounds (:class:`app.worker_server.BoundedStopServer`). The servers a worker runs are in
:mod:`app.worker_server`.
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing
import os
import selectors
import signal
import socket
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from multiprocessing.process import BaseProcess
from typing import Any

import uvicorn
from uvicorn.config import STARTUP_FAILURE

from app.log_lines import server_log_config
from app.worker_server import EXIT_MARGIN_S, GRACE_S, REPORT, BoundedStopServer, worker_main

log = logging.getLogger("uvicorn.error")

#: Seconds after that before the parent kills a worker that is still there.
KILL_MARGIN_S = 5.0


def stop_timeout_s(grace_s: float) -> float:
    """How long the parent waits for a stopping worker before it kills it."""
    return grace_s + EXIT_MARGIN_S + KILL_MARGIN_S


@dataclass
class _Worker:
    """The parent's view of one worker: its process, channel and connection counts."""

    process: BaseProcess
    channel: socket.socket
    sent: int = 0
    received: int = 0
    open: int = 0
    ready: bool = False
    _buffer: bytes = b""

    @property
    def load(self) -> int:
        """Open connections, counting those sent but not yet reported as received."""
        return self.open + self.sent - self.received

    def hand(self, conn: socket.socket) -> None:
        socket.send_fds(self.channel, [b"c"], [conn.fileno()])
        self.sent += 1

    def read_reports(self) -> bool:
        """Take the reports waiting on the channel; False at end of file (the worker is gone)."""
        try:
            data = self.channel.recv(4096)
        except BlockingIOError:
            return True
        except OSError:
            return False
        if not data:
            return False
        self._buffer += data
        while len(self._buffer) >= REPORT.size:
            self.received, self.open = REPORT.unpack_from(self._buffer)
            self._buffer = self._buffer[REPORT.size:]
            self.ready = True
        return True


class Balancer:
    """The parent process: accepts connections and gives each to the least-loaded worker."""

    def __init__(self, app: str, host: str, port: int, workers: int, options: dict[str, Any]) -> None:
        if workers < 1:
            raise ValueError("workers must be at least 1")
        self.app, self.workers_wanted, self.options = app, workers, options
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.listener = socket.create_server((host, port), family=family, backlog=options.get("backlog", 2048))
        self.listener.setblocking(False)
        self.address = self.listener.getsockname()
        self._ctx = multiprocessing.get_context("spawn")
        self.workers: list[_Worker] = []
        self._selector = selectors.DefaultSelector()
        self._stopping = False
        self.exit_code = 0

    def _spawn(self) -> _Worker:
        parent_end, child_end = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        process = self._ctx.Process(target=worker_main, args=(child_end, self.app, self.options),
                                    name="resonance-worker", daemon=False)
        process.start()
        child_end.close()
        parent_end.setblocking(False)
        worker = _Worker(process, parent_end)
        self._selector.register(parent_end, selectors.EVENT_READ, worker)
        log.info("Started worker process [%d]", process.pid)
        return worker

    def _retire(self, worker: _Worker) -> None:
        self._selector.unregister(worker.channel)
        worker.channel.close()
        worker.process.join(timeout=5)
        self.workers.remove(worker)
        if self._stopping:
            return
        if not worker.ready:
            log.error("Worker process [%d] stopped before it started serving (exit code %s); stopping",
                      worker.process.pid, worker.process.exitcode)
            self.exit_code = STARTUP_FAILURE
            self.stop()
            return
        log.warning("Worker process [%d] stopped (exit code %s); starting another",
                    worker.process.pid, worker.process.exitcode)
        self.workers.append(self._spawn())

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # e.g. out of descriptors: try again shortly, without spinning
                log.warning("accept failed: %s", exc)
                time.sleep(0.1)
                return
            try:
                for worker in sorted(self.workers, key=lambda w: (w.load, not w.ready)):
                    try:
                        worker.hand(conn)
                        break
                    except OSError:
                        continue  # that worker is going away; try the next
            finally:
                conn.close()  # the worker holds its own descriptor now

    def stop(self, *_: object) -> None:
        """Stop accepting and ask every worker to stop (from a signal handler or after a failure)."""
        self._stopping = True

    def run(self) -> int:
        """Serve until stopped; the exit code."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self.stop)
        self._selector.register(self.listener, selectors.EVENT_READ, None)
        self.workers = [self._spawn() for _ in range(self.workers_wanted)]
        host, port = self.address[:2]
        log.info("Resonance on http://%s:%d: %d workers, each new connection to the least loaded",
                 host, port, self.workers_wanted)
        while not self._stopping:
            for key, _ in self._selector.select(timeout=0.5):
                if key.data is None:
                    self._accept()
                elif not key.data.read_reports():
                    self._retire(key.data)
            for worker in [w for w in self.workers if not w.process.is_alive()]:
                self._retire(worker)
        self._shutdown()
        return self.exit_code

    def _shutdown(self) -> None:
        self._selector.unregister(self.listener)
        self.listener.close()
        for worker in self.workers:
            pid = worker.process.pid  # None only for a process never started
            if pid is not None and worker.process.is_alive():
                os.kill(pid, signal.SIGTERM)
        deadline = time.monotonic() + stop_timeout_s(self.options.get("timeout_graceful_shutdown") or GRACE_S)
        for worker in self.workers:
            worker.process.join(timeout=max(0.0, deadline - time.monotonic()))
            if worker.process.is_alive():
                log.warning("Worker process [%d] did not stop in time; killing it", worker.process.pid)
                worker.process.kill()
                worker.process.join()
            worker.channel.close()
        self._selector.close()
        log.info("Stopped")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m app.serve", description=__doc__.split("\n\n")[0])
    parser.add_argument("app", nargs="?", default="app.main:app", help="the ASGI application (default app.main:app)")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument("--log-level", default="info",
                        choices=["critical", "error", "warning", "info", "debug", "trace"])
    access = parser.add_mutually_exclusive_group()
    access.add_argument("--access-log", action="store_true",
                        help="uvicorn's access lines too (the application logs every request as JSON already)")
    access.add_argument("--no-access-log", action="store_true", help="no uvicorn access lines (the default)")
    parser.add_argument("--timeout-graceful-shutdown", type=float, default=GRACE_S, metavar="SECONDS",
                        help=f"after a stop, how long open requests may run before they are cancelled "
                             f"(default {GRACE_S:g}); streams end at once, and a worker still running "
                             f"{EXIT_MARGIN_S:g} s later ends itself")
    return parser


def can_hand_off() -> bool:
    """Whether this platform can pass connections between processes."""
    return hasattr(socket, "send_fds") and hasattr(socket, "AF_UNIX")


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.workers < 1:
        build_parser().error("--workers must be at least 1")
    if args.timeout_graceful_shutdown < 0:
        build_parser().error("--timeout-graceful-shutdown must be at least 0")
    # uvicorn's own lines as JSON, like the application's (one format on stderr); its access
    # lines only when asked for, as app.access already logs each request with its id and time
    options: dict[str, Any] = {"log_level": args.log_level, "access_log": args.access_log,
                               "log_config": server_log_config(args.log_level),
                               "timeout_graceful_shutdown": args.timeout_graceful_shutdown}
    if args.workers == 1:
        server = BoundedStopServer(uvicorn.Config(args.app, host=args.host, port=args.port, **options))
        server.run()
        return 0 if server.started else STARTUP_FAILURE
    if not can_hand_off():
        uvicorn.run(args.app, host=args.host, port=args.port, workers=args.workers, **options)
        return 0
    uvicorn.Config(args.app, **options)  # configures logging in this process as in the workers
    try:
        balancer = Balancer(args.app, args.host, args.port, args.workers, options)
    except OSError as exc:  # e.g. the address is in use
        log.error("cannot listen on %s:%d: %s", args.host, args.port, exc)
        return 1
    return balancer.run()


if __name__ == "__main__":
    sys.exit(main())
