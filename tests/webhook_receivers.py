"""Webhook receivers on loopback for the tests: one that answers at once, one that drips its answer."""

from __future__ import annotations

import select
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any


class Receiver:
    """A loopback HTTP server recording each POST; the first ``fail`` answers are 503."""

    def __init__(self, fail: int = 0) -> None:
        self.fail = fail
        self.received: list[dict[str, Any]] = []
        self.lock = threading.Lock()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                body = self.rfile.read(int(self.headers["Content-Length"]))
                with outer.lock:
                    outer.received.append({"headers": dict(self.headers), "body": body})
                    failing = outer.fail > 0
                    outer.fail -= failing
                self.send_response(503 if failing else 204)
                self.send_header("Content-Length", "0")
                self.end_headers()

            def log_message(self, *args: Any) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/hook"

    def wait_for(self, n: int, timeout: float = 30.0) -> list[dict[str, Any]]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if len(self.received) >= n:
                    return list(self.received)
            time.sleep(0.05)
        raise AssertionError(f"received {len(self.received)} of {n} posts")

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


class DrippingReceiver:
    """Reads each POST whole, then sends its answer one byte every ``interval`` seconds.

    The answer is a complete ``200 OK`` with a body: sent at this pace it takes about
    ``interval × len(ANSWER)`` seconds (some 40 s at 0.5 s). With ``prompt_status`` the status
    line and headers go at once and only the body drips. Counts the connections, the most
    open at once, and for each whether the client hung up before the answer was complete.
    """

    BODY = b"x" * 24
    HEAD = b"HTTP/1.1 200 OK\r\nContent-Type: text/plain\r\nContent-Length: 24\r\n\r\n"
    ANSWER = HEAD + BODY

    def __init__(self, interval: float = 0.5, prompt_status: bool = False) -> None:
        self.interval, self.prompt_status = interval, prompt_status
        self.lock = threading.Lock()
        self.connections = 0
        self.open = 0
        self.most_open = 0
        #: per connection: bytes of the answer sent when it ended, and whether the client cut it short
        self.ended: list[tuple[int, bool]] = []
        self._closing = threading.Event()
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.thread = threading.Thread(target=self._accept, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/hook"

    def _accept(self) -> None:
        while not self._closing.is_set():
            try:
                conn, _ = self.sock.accept()
            except OSError:
                continue
            threading.Thread(target=self._answer, args=(conn,), daemon=True).start()

    def _answer(self, conn: socket.socket) -> None:
        with self.lock:
            self.connections += 1
            self.open += 1
            self.most_open = max(self.most_open, self.open)
        sent, cut = 0, False
        try:
            conn.settimeout(10)
            request = b""
            while b"\r\n\r\n" not in request:
                request += conn.recv(65536)
            head, _, body = request.partition(b"\r\n\r\n")
            length = next(int(line.split(b":")[1]) for line in head.split(b"\r\n")
                          if line.lower().startswith(b"content-length:"))
            while len(body) < length:
                body += conn.recv(65536)
            if self.prompt_status:
                conn.sendall(self.HEAD)
                sent = len(self.HEAD)
            while sent < len(self.ANSWER) and not self._closing.is_set():
                conn.sendall(self.ANSWER[sent:sent + 1])
                sent += 1
                readable, _, _ = select.select([conn], [], [], self.interval)
                if readable and not conn.recv(1):  # the client hung up: known at once, not at the next byte
                    cut = True
                    break
        except OSError:
            cut = True
        finally:
            conn.close()
            with self.lock:
                self.open -= 1
                self.ended.append((sent, cut or sent < len(self.ANSWER)))

    def wait_open(self, timeout: float = 10.0) -> None:
        """Until a post is being answered."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self.lock:
                if self.open:
                    return
            time.sleep(0.02)
        raise AssertionError("no post reached the dripping receiver")

    def close(self) -> None:
        self._closing.set()
        self.sock.close()
        self.thread.join(5)
