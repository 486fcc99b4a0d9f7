"""The uvicorn servers a worker runs (docs/serving.md): :class:`BoundedStopServer`, whose stop takes
at most its grace period and :data:`EXIT_MARGIN_S`, and :class:`HandoffServer`, which serves the
connections the parent (:mod:`app.serve`, the least-connections balancer) hands it and reports its
counts back. A worker process starts at :func:`worker_main`.
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import struct
import sys
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any

import uvicorn
from uvicorn.config import STARTUP_FAILURE

log = logging.getLogger("uvicorn.error")

#: A worker's report: connections received so far, connections open now (network order).
REPORT = struct.Struct("!QQ")
#: Seconds a stopping server waits for its open requests before it cancels them (uvicorn's
#: ``timeout_graceful_shutdown``), unless ``--timeout-graceful-shutdown`` says otherwise.
GRACE_S = 10.0
#: Seconds after the grace period that a server still running (the application's shutdown
#: hook, or work that ignores cancellation: a thread, a blocked event loop) ends itself.
EXIT_MARGIN_S = 5.0


class BoundedStopServer(uvicorn.Server):
    """A uvicorn server whose stop takes at most its grace period and :data:`EXIT_MARGIN_S`.

    uvicorn waits ``timeout_graceful_shutdown`` for open requests, cancels them, and runs
    the application's shutdown. A cancelled request whose work runs in a thread only ends
    when the thread returns, and neither the cancellation nor the signal handler can act
    while the event loop is blocked; so the first stop request (a signal, or the end of a
    worker's channel) also starts a timer thread that ends the process with exit code 1 if
    it is still running at the deadline. Without a grace period (None) it waits as uvicorn
    does.
    """

    def __init__(self, config: uvicorn.Config) -> None:
        super().__init__(config)
        self._deadline: threading.Timer | None = None

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        super().handle_exit(sig, frame)
        self.arm_exit_deadline()

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        self.arm_exit_deadline()
        await super().shutdown(sockets)

    def arm_exit_deadline(self) -> None:
        """Start the timer that ends the process if it has not stopped in time (once)."""
        grace = self.config.timeout_graceful_shutdown
        if self._deadline is not None or grace is None:
            return
        self._deadline = threading.Timer(grace + EXIT_MARGIN_S, self._exit_now, args=(grace + EXIT_MARGIN_S,))
        self._deadline.daemon = True
        self._deadline.start()

    @staticmethod
    def _exit_now(after_s: float) -> None:
        log.error("Process [%d] still running %.0f s after it was asked to stop; exiting", os.getpid(), after_s)
        for handler in logging.getLogger("uvicorn.error").handlers + logging.getLogger().handlers:
            handler.flush()
        os._exit(1)


class HandoffServer(BoundedStopServer):
    """A uvicorn server that serves the connections handed to it over ``channel``.

    Instead of listening, it reads file descriptors of accepted connections
    from the channel (one byte and one descriptor per message) and adopts
    each; on every tick of uvicorn's main loop (10 a second) it reports its
    counts to the parent when they changed. End of file on the channel means
    the parent is gone: the server stops.
    """

    def __init__(self, config: uvicorn.Config, channel: socket.socket) -> None:
        super().__init__(config)
        self.channel = channel
        self.received = 0
        #: Connections received but not yet adopted (not yet among the server's connections).
        self.adopting = 0
        self._reported: tuple[int, int] | None = None

    async def startup(self, sockets: list[socket.socket] | None = None) -> None:
        await self.lifespan.startup()
        if self.lifespan.should_exit:
            sys.exit(STARTUP_FAILURE)
        config, loop = self.config, asyncio.get_running_loop()

        def create_protocol() -> asyncio.Protocol:
            return config.http_protocol_class(  # type: ignore[call-arg]
                config=config, server_state=self.server_state, app_state=self.lifespan.state)

        self.servers = []
        self.channel.setblocking(False)
        loop.add_reader(self.channel.fileno(), self._receive, loop, create_protocol)
        self.started = True
        self._report()  # the first report tells the parent this worker serves

    def _receive(self, loop: asyncio.AbstractEventLoop, create_protocol: Callable[[], asyncio.Protocol]) -> None:
        while True:
            try:
                data, fds, _, _ = socket.recv_fds(self.channel, 1, 1)
            except BlockingIOError:
                return
            except OSError:
                data, fds = b"", []
            if not data and not fds:  # the parent is gone
                loop.remove_reader(self.channel.fileno())
                self.should_exit = True
                return
            for fd in fds:
                self.received += 1
                conn = socket.socket(fileno=fd)
                if self.should_exit:
                    conn.close()
                    continue
                self.adopting += 1
                task = loop.create_task(self._adopt(loop, conn, create_protocol))
                self.server_state.tasks.add(task)
                task.add_done_callback(self.server_state.tasks.discard)

    async def _adopt(self, loop: asyncio.AbstractEventLoop, conn: socket.socket,
                     create_protocol: Callable[[], asyncio.Protocol]) -> None:
        try:
            conn.setblocking(False)
            await loop.connect_accepted_socket(create_protocol, conn)
        except OSError:  # the client left before it was adopted
            conn.close()
        finally:
            self.adopting -= 1

    def _report(self) -> None:
        counts = (self.received, len(self.server_state.connections) + self.adopting)
        if counts == self._reported:
            return
        try:
            self.channel.send(REPORT.pack(*counts))
            self._reported = counts
        except BlockingIOError:  # the parent is busy: report at a later tick
            pass
        except OSError:
            self.should_exit = True

    async def on_tick(self, counter: int) -> bool:
        self._report()
        return await super().on_tick(counter)

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        try:
            asyncio.get_running_loop().remove_reader(self.channel.fileno())
        except (ValueError, OSError):
            pass
        await super().shutdown(sockets)


def worker_main(channel: socket.socket, app: str, options: dict[str, Any]) -> None:
    """Entry point of a worker process (spawned: it imports the application itself)."""
    config = uvicorn.Config(app, **options)
    HandoffServer(config, channel).run()
