"""Helpers for tests that run the service as real processes."""

from __future__ import annotations

import http.client
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

from app.db.migrations import upgrade_to_head
from app.observability import MULTIPROCESS_ENV
from tests.helpers import free_port

REPO = Path(__file__).resolve().parents[1]


def stop_process_group(proc: subprocess.Popen, grace_s: float = 30.0) -> None:
    """SIGTERM to the process group ``proc`` leads (started with ``start_new_session``), and
    SIGKILL if it has not exited within ``grace_s`` seconds."""
    if proc.poll() is not None:
        return
    os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)


class Served:
    """``python -m app.serve --workers N`` on a loopback port, its log in a file."""

    def __init__(self, tmp: Path, workers: int, app: str = "app.main:app", *, keys: str | None = None,
                 access_log: bool = False, log_level: str = "info", options: tuple[str, ...] = ()) -> None:
        url = f"sqlite:///{tmp / 'serve.db'}"
        upgrade_to_head(url)
        (tmp / "metrics").mkdir(exist_ok=True)
        self.port, self.workers = free_port(), workers
        self.log = tmp / "serve.log"
        env = {**os.environ, "DATABASE_URL": url, "LOG_LEVEL": "INFO", MULTIPROCESS_ENV: str(tmp / "metrics")}
        env.pop("PHM_API_KEYS", None)
        if keys:
            env["PHM_API_KEYS"] = keys
        with self.log.open("ab") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "app.serve", app, "--host", "127.0.0.1", "--port", str(self.port),
                 "--workers", str(workers), "--log-level", log_level,
                 *(("--access-log",) if access_log else ()), *options],
                cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)

    def wait_started(self, workers: int, timeout: float = 60) -> None:
        """Until ``workers`` workers have finished their start-up (counted in the log); with one
        worker, which is uvicorn itself listening, until it listens too."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            text = self.log.read_text()
            if text.count("Application startup complete") >= workers and (
                    self.workers > 1 or "Uvicorn running on" in text):
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        raise RuntimeError(f"the workers did not start: {self.log.read_text()[-2000:]}")

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def connect(self) -> http.client.HTTPConnection:
        return http.client.HTTPConnection("127.0.0.1", self.port, timeout=30)

    def worker_of(self, conn: http.client.HTTPConnection) -> int:
        """The pid of the worker that answers a request on ``conn`` (from its access log line)."""
        rid = uuid.uuid4().hex
        conn.request("GET", "/healthz", headers={"X-Request-ID": rid})
        response = conn.getresponse()
        response.read()
        assert response.status == 200
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            pid = logged_pid(self.log, rid)
            if pid is not None:
                return pid
            time.sleep(0.05)
        raise AssertionError(f"no log line for request {rid}")

    def stop(self) -> None:
        stop_process_group(self.proc, grace_s=30)


def logged_pid(log: Path, needle: str) -> int | None:
    """The pid in the service's JSON log line that contains ``needle``, once fully written."""
    for line in log.read_text().splitlines():
        if line.startswith("{") and needle in line:
            try:  # a worker may be writing the line right now
                return int(json.loads(line)["pid"])
            except ValueError:
                return None
    return None
