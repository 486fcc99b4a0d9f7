"""The one launcher of the service as a real process, for the tests that need one.

:class:`ServiceProcess` starts ``uvicorn app.main:app`` (one process) or ``python -m app.serve
--workers N`` on a loopback port and a migrated SQLite database under a temporary folder, its
log in a file; it can be killed and started again on the same port and database. What a test
needs differently (workers, keys, settings, database and log names, log level, extra options)
are its parameters. :class:`Served` and :class:`LiveServer` are its two usual settings: the
multi-process server with its metrics folder, and one uvicorn process logging warnings only.
The ``service_process`` fixture (tests/conftest.py) starts one for a test and stops it after.
"""

from __future__ import annotations

import http.client
import json
import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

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


class ServiceProcess:
    """The service in a process of its own on ``127.0.0.1:<port>``, on ``sqlite:///<tmp>/<database>``.

    ``workers=None`` runs ``uvicorn`` itself (one process); a number runs ``app.serve`` with that
    many workers. ``env`` adds settings (after the database URL and ``LOG_LEVEL``); ``keys`` is
    ``PHM_API_KEYS`` (unset otherwise); ``metrics`` is the multi-process metrics folder (unset
    otherwise). Nothing starts until :meth:`start`.
    """

    def __init__(self, tmp: Path, *, workers: int | None = None, app: str = "app.main:app",
                 keys: str | None = None, env: Mapping[str, str] | None = None, database: str = "live.db",
                 log: str = "server.log", log_level: str = "warning", env_log_level: str | None = None,
                 access_log: bool = False, metrics: Path | None = None, options: Sequence[str] = (),
                 grace_s: float = 15.0) -> None:
        tmp.mkdir(parents=True, exist_ok=True)
        self.database_url = f"sqlite:///{tmp / database}"
        upgrade_to_head(self.database_url)
        self.port, self.workers, self.grace_s = free_port(), workers, grace_s
        self.log = tmp / log
        self.env = {**os.environ, "DATABASE_URL": self.database_url,
                    "LOG_LEVEL": (env_log_level or log_level).upper()}
        self.env.pop("PHM_API_KEYS", None)
        self.env.pop(MULTIPROCESS_ENV, None)
        if metrics is not None:
            metrics.mkdir(parents=True, exist_ok=True)
            self.env[MULTIPROCESS_ENV] = str(metrics)
        if keys:
            self.env["PHM_API_KEYS"] = keys
        self.env.update(env or {})
        host = ["--host", "127.0.0.1", "--port", str(self.port), "--log-level", log_level]
        if workers is None:
            self.command = [sys.executable, "-m", "uvicorn", app, *host,
                            *(() if access_log else ("--no-access-log",)), *options]
        else:
            self.command = [sys.executable, "-m", "app.serve", app, *host, "--workers", str(workers),
                            *(("--access-log",) if access_log else ()), *options]
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, wait: bool = True) -> ServiceProcess:
        """Start the process (again, after :meth:`kill` or :meth:`stop`); with ``wait``, until it answers."""
        with self.log.open("ab") as out:
            self.proc = subprocess.Popen(self.command, cwd=REPO, env=self.env, stdout=out,
                                         stderr=subprocess.STDOUT, start_new_session=True)
        if wait:
            self.wait_ready()
        return self

    def wait_ready(self, timeout: float = 60.0) -> None:
        """Until ``/healthz`` answers 200; an error with the log's end if the process exits first."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc is not None and self.proc.poll() is not None:
                raise RuntimeError(f"the server exited: {self.log.read_text()[-2000:]}")
            try:
                conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=1.0)
                try:
                    conn.request("GET", "/healthz")
                    if conn.getresponse().status == 200:
                        return
                finally:
                    conn.close()
            except (OSError, http.client.HTTPException):
                pass
            time.sleep(0.1)
        raise RuntimeError(f"the server did not start: {self.log.read_text()[-2000:]}")

    def wait_started(self, workers: int, timeout: float = 60) -> None:
        """Until ``workers`` workers have finished their start-up (counted in the log); with one
        worker, which is uvicorn itself listening, until it listens too."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            text = self.log.read_text()
            if text.count("Application startup complete") >= workers and (
                    (self.workers or 1) > 1 or "Uvicorn running on" in text):
                return
            if self.proc is not None and self.proc.poll() is not None:
                break
            time.sleep(0.1)
        raise RuntimeError(f"the workers did not start: {self.log.read_text()[-2000:]}")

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

    def request(self, method: str, path: str, body: Any = None, key: str | None = None) -> tuple[int, Any]:
        """One JSON request: (status, the parsed body, or its text when it is not JSON)."""
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=60)
        headers = {"Content-Type": "application/json"}
        if key:
            headers["X-API-Key"] = key
        conn.request(method, path, None if body is None else json.dumps(body), headers)
        r = conn.getresponse()
        data = r.read()
        conn.close()
        try:
            return r.status, json.loads(data) if data else None
        except ValueError:
            return r.status, data.decode()

    def post(self, path: str, body: Any, key: str | None = None) -> Any:
        """POST ``body``; the answer's body, which must be a 200 or a 201."""
        status, data = self.request("POST", path, body, key)
        assert status in (200, 201), (status, data)
        return data

    def kill(self) -> None:
        """SIGKILL: the process dies at once, whatever it was doing."""
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=10)

    def stop(self) -> None:
        """SIGTERM, then SIGKILL after the grace period."""
        if self.proc is not None:
            stop_process_group(self.proc, grace_s=self.grace_s)


class Served(ServiceProcess):
    """``python -m app.serve --workers N`` with its metrics folder, logging at INFO into ``serve.log``;
    started at once (not waited for: :meth:`wait_started` counts the workers)."""

    def __init__(self, tmp: Path, workers: int, app: str = "app.main:app", *, keys: str | None = None,
                 access_log: bool = False, log_level: str = "info", options: tuple[str, ...] = ()) -> None:
        super().__init__(tmp, workers=workers, app=app, keys=keys, database="serve.db", log="serve.log",
                         log_level=log_level, env_log_level="INFO", access_log=access_log,
                         metrics=tmp / "metrics", options=options, grace_s=30.0)
        self.start(wait=False)


class LiveServer(ServiceProcess):
    """``uvicorn app.main:app``, logging warnings only into ``server.log``; :meth:`start` starts it."""

    def __init__(self, tmp: Path, *, keys: str | None = None, env: Mapping[str, str] | None = None,
                 database: str = "live.db", options: Sequence[str] = (), grace_s: float = 15.0) -> None:
        super().__init__(tmp, keys=keys, env=env, database=database, options=options, grace_s=grace_s)


def logged_pid(log: Path, needle: str) -> int | None:
    """The pid in the service's JSON log line that contains ``needle``, once fully written."""
    for line in log.read_text().splitlines():
        if line.startswith("{") and needle in line:
            try:  # a worker may be writing the line right now
                return int(json.loads(line)["pid"])
            except ValueError:
                return None
    return None
