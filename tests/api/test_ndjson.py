"""The NDJSON body reader: lines cut from chunks in bounded memory, a line past its limit
skipped without being held, the stream's total limit, a client hanging up, a server stopping."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

import pytest
from starlette.requests import ClientDisconnect

from app.api.ndjson import OVERLONG, STOPPING, STREAM_LIMIT, LineSplitter, body_lines


def _split(chunks: list[bytes], limit: int) -> list[bytes | object]:
    splitter = LineSplitter(limit)
    out: list[bytes | object] = []
    for chunk in chunks:
        out.extend(splitter.feed(chunk))
    out.extend(splitter.finish())
    return out


def test_lines_are_cut_wherever_the_chunks_end():
    text = b'{"a": 1}\n\n{"b": 2}\r\n{"c": 3}'
    whole = _split([text], 100)
    assert whole == [b'{"a": 1}', b"", b'{"b": 2}\r', b'{"c": 3}']
    for size in (1, 2, 3, 7):
        assert _split([text[i:i + size] for i in range(0, len(text), size)], 100) == whole


def test_a_line_of_the_limit_passes_and_one_byte_more_is_overlong():
    assert _split([b"x" * 8 + b"\n"], 8) == [b"x" * 8]
    assert _split([b"x" * 9 + b"\nok\n"], 8) == [OVERLONG, b"ok"]
    assert _split([b"x" * 4, b"x" * 5, b"\nok"], 8) == [OVERLONG, b"ok"]  # passes the limit across chunks
    assert _split([b"x" * 9], 8) == [OVERLONG]  # an unfinished last line too


def test_a_line_past_its_limit_is_reported_once_and_never_held():
    splitter, limit, held_most = LineSplitter(64 * 1024), 64 * 1024, 0
    out: list[bytes | object] = []
    for _ in range(160):  # 10 MiB with no newline, in 64 KiB chunks
        out.extend(splitter.feed(b"y" * 65536))
        held_most = max(held_most, len(splitter._line))
    out.extend(splitter.feed(b"tail\n{}\n"))
    assert out == [OVERLONG, b"{}"]
    assert held_most <= limit


def test_the_splitter_refuses_a_limit_below_one_byte():
    with pytest.raises(ValueError, match="max_line_bytes"):
        LineSplitter(0)


class Body:
    """An ASGI ``receive`` giving ``chunks`` one message each, then waiting (or hanging up)."""

    def __init__(self, chunks: list[bytes], *, then: str = "end") -> None:
        self.chunks, self.then, self.calls = list(chunks), then, 0
        self.cancelled = False

    async def __call__(self) -> dict:
        self.calls += 1
        if self.chunks:
            chunk = self.chunks.pop(0)
            return {"type": "http.request", "body": chunk,
                    "more_body": bool(self.chunks) or self.then != "end"}
        if self.then == "disconnect":
            return {"type": "http.disconnect"}
        try:
            await asyncio.Event().wait()  # a client that sends nothing more and stays connected
        except asyncio.CancelledError:
            self.cancelled = True
            raise
        raise AssertionError("unreachable")


def _read(body: Body, *, max_line: int = 100, max_stream: int = 10_000,
          stopping: Callable[[], bool] = lambda: False) -> list[bytes | object]:
    async def run() -> list[bytes | object]:
        return [item async for item in body_lines(body, max_line_bytes=max_line, max_stream_bytes=max_stream,
                                                  stopping=stopping, poll_s=0.01)]
    return asyncio.run(run())


def test_a_body_is_read_to_its_end():
    assert _read(Body([b"a\nb", b"b\n", b"c"])) == [b"a", b"bb", b"c"]


def test_past_the_stream_limit_the_lines_within_it_come_then_the_cut_and_nothing_more_is_read():
    body = Body([b"one\ntwo\nthr", b"ee\nfour\n", b"five\n", b"six\n"])
    assert _read(body, max_stream=15) == [b"one", b"two", b"three", STREAM_LIMIT]  # 15 bytes: up to "thr|ee\nf"
    assert body.calls == 2
    exact = Body([b"one\ntwo\n"])
    assert _read(exact, max_stream=8) == [b"one", b"two"]  # at the limit, not past it


def test_a_client_hanging_up_mid_body_is_a_client_disconnect():
    with pytest.raises(ClientDisconnect):
        _read(Body([b"a\n", b"b"], then="disconnect"))


def test_a_server_stopping_while_the_client_is_silent_ends_the_reading():
    body, flag = Body([b"a\n"], then="wait"), {"stop": False}

    def stopping() -> bool:
        return flag["stop"]

    async def run() -> list[bytes | object]:
        out: list[bytes | object] = []
        async for item in body_lines(body, max_line_bytes=100, max_stream_bytes=1000, stopping=stopping,
                                     poll_s=0.01):
            out.append(item)
            if len(out) == 1:  # asked to stop a little after the first line, while waiting for more
                asyncio.get_running_loop().call_later(0.05, flag.update, {"stop": True})
        return out

    assert asyncio.run(run()) == [b"a", STOPPING]
    assert body.cancelled  # the pending read was given up, not left behind


def test_a_server_stopping_ends_the_reading_between_lines_of_one_chunk():
    seen: list[bytes | object] = []

    def stopping() -> bool:
        return len(seen) >= 1

    async def run() -> None:
        async for item in body_lines(Body([b"a\nb\nc\n"]), max_line_bytes=100, max_stream_bytes=1000,
                                     stopping=stopping, poll_s=0.01):
            seen.append(item)

    asyncio.run(run())
    assert seen == [b"a", STOPPING]
