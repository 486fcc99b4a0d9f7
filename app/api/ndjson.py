"""Reading an NDJSON request body line by line, in bounded memory (SPEC §5 limits).

The body of ``POST /v1/assets/{id}/measurements`` with ``application/x-ndjson`` is a
stream meant to run for a long time, so it is not read whole: :class:`LineSplitter` cuts
the chunks the server delivers into lines as they come, holding at most one line of
``max_line_bytes`` at a time. A longer line is reported as :data:`OVERLONG` as soon as it
passes the limit, and the rest of it is skipped up to its newline without being kept.
:func:`body_lines` adds the total limit of a stream (``MAX_STREAM_BYTES``) and ends the
reading when the client hangs up or the server is stopping.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
from collections.abc import AsyncIterator, Callable, Iterator

from starlette.requests import ClientDisconnect
from starlette.types import Receive


class Cut(enum.Enum):
    """What is yielded in place of a line."""

    #: a line longer than the line limit (already skipped, or being skipped, to its newline)
    OVERLONG = "overlong"
    #: the body passed the stream's total limit: nothing after this is read
    STREAM_LIMIT = "stream-limit"
    #: the server is stopping: nothing after this is read
    STOPPING = "stopping"


OVERLONG = Cut.OVERLONG
STREAM_LIMIT = Cut.STREAM_LIMIT
STOPPING = Cut.STOPPING


class LineSplitter:
    """Cuts chunks of bytes into lines without their ``\\n``, in bounded memory.

    :meth:`feed` yields each complete line of at most ``max_line_bytes`` bytes, and
    :data:`OVERLONG` once for each longer line, at the moment it passes the limit; the
    rest of that line is dropped as it arrives. :meth:`finish` yields a last line
    that had no newline. Blank lines are yielded too (the caller skips them).
    """

    def __init__(self, max_line_bytes: int) -> None:
        if max_line_bytes < 1:
            raise ValueError("max_line_bytes must be at least 1")
        self.max_line_bytes = max_line_bytes
        self._line = bytearray()
        self._skipping = False

    def feed(self, chunk: bytes) -> Iterator[bytes | Cut]:
        """The lines that ``chunk`` completes (or starts and overflows)."""
        view, start, size = memoryview(chunk), 0, len(chunk)
        while start < size:
            newline = chunk.find(b"\n", start)
            end = size if newline < 0 else newline
            if not self._skipping:
                if len(self._line) + (end - start) > self.max_line_bytes:
                    self._line.clear()
                    self._skipping = True
                    yield OVERLONG
                else:
                    self._line += view[start:end]
            if newline < 0:
                return
            if self._skipping:
                self._skipping = False
            else:
                line = bytes(self._line)
                self._line.clear()
                yield line
            start = newline + 1

    def finish(self) -> Iterator[bytes]:
        """The last line, when the body did not end with a newline."""
        if self._line and not self._skipping:
            yield bytes(self._line)
        self._line.clear()
        self._skipping = False


async def _chunks(receive: Receive, stopping: Callable[[], bool], poll_s: float) -> AsyncIterator[bytes | Cut]:
    """The body's chunks as the server delivers them; :data:`STOPPING` (and no more) when
    ``stopping()`` turns true while waiting. Raises ClientDisconnect when the client hangs up."""
    while True:
        pending = asyncio.ensure_future(receive())
        while not pending.done():
            await asyncio.wait({pending}, timeout=poll_s)
            if not pending.done() and stopping():
                pending.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await pending
                yield STOPPING
                return
        message = pending.result()
        if message["type"] == "http.disconnect":
            raise ClientDisconnect()
        body = message.get("body", b"")
        if body:
            yield body
        if not message.get("more_body", False):
            return


async def body_lines(receive: Receive, *, max_line_bytes: int, max_stream_bytes: int,
                     stopping: Callable[[], bool], poll_s: float = 0.5) -> AsyncIterator[bytes | Cut]:
    """The lines of a request body read through ``receive``, and the cuts between them.

    Yields lines (blank ones too) and :data:`OVERLONG` as :class:`LineSplitter` does.
    Past ``max_stream_bytes`` bytes of body, the lines complete within the limit are
    yielded, then :data:`STREAM_LIMIT`, and nothing more is read. When the server is
    stopping (``stopping()`` is asked after each line, and every ``poll_s`` seconds while
    the client sends nothing), :data:`STOPPING` ends it the same way. Raises
    ClientDisconnect when the client hangs up before the end of its body.
    """
    splitter, total = LineSplitter(max_line_bytes), 0
    async for chunk in _chunks(receive, stopping, poll_s):
        if isinstance(chunk, Cut):
            yield chunk
            return
        allowed = max_stream_bytes - total
        total += len(chunk)
        for item in splitter.feed(chunk[:allowed] if len(chunk) > allowed else chunk):
            yield item
            if stopping():
                yield STOPPING
                return
        if total > max_stream_bytes:
            yield STREAM_LIMIT
            return
    for line in splitter.finish():
        yield line
