"""A real service on loopback for the client and command-line tests: uvicorn in a subprocess
on a temporary, migrated SQLite database, which can be stopped and started again on the
same port and database."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx

from app.db.migrations import upgrade_to_head
from tests.helpers import free_port
from tests.processes import REPO, stop_process_group


class LiveServer:
    """``uvicorn app.main:app`` on ``127.0.0.1:<port>``, its log in ``<tmp>/server.log``."""

    def __init__(self, tmp: Path, *, api_keys: str | None = None) -> None:
        tmp.mkdir(parents=True, exist_ok=True)
        self.database_url = f"sqlite:///{tmp / 'live.db'}"
        upgrade_to_head(self.database_url)
        self.port = free_port()
        self.log = tmp / "server.log"
        self.env = {**os.environ, "DATABASE_URL": self.database_url, "LOG_LEVEL": "WARNING"}
        self.env.pop("PHM_API_KEYS", None)
        self.env.pop("PROMETHEUS_MULTIPROC_DIR", None)
        if api_keys:
            self.env["PHM_API_KEYS"] = api_keys
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, wait: bool = True) -> LiveServer:
        with self.log.open("ab") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1", "--port", str(self.port),
                 "--log-level", "warning", "--no-access-log"],
                cwd=REPO, env=self.env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        if wait:
            self.wait_ready()
        return self

    def wait_ready(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc is not None and self.proc.poll() is not None:
                raise RuntimeError(f"the server exited: {self.log.read_text()[-2000:]}")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1.0).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        raise RuntimeError(f"the server did not start: {self.log.read_text()[-2000:]}")

    def kill(self) -> None:
        """SIGKILL: the process dies at once, whatever it was doing."""
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=10)

    def stop(self) -> None:
        if self.proc is not None:
            stop_process_group(self.proc, grace_s=15)
