"""A throw-away PostgreSQL cluster the test owns, so it can stop and start it.

Uses the installed server binaries (``/usr/lib/postgresql/<v>/bin``); under root the
server runs as the ``postgres`` user, as PostgreSQL insists. ``cluster_or_skip``
skips the calling test, saying why, where no cluster can be made.
"""

from __future__ import annotations

import glob
import os
import shlex
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

from tests.helpers import free_port


def _server_bin() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin"), key=lambda p: [int(x) for x in p.split("/")[-2].split(".")
                                                                          if x.isdigit()])
    return Path(found[-1]) if found and Path(found[-1], "initdb").exists() else None


class Cluster:
    """One cluster in ``root`` on a free loopback port, with ``stop`` and ``start``."""

    def __init__(self, bin_dir: Path, root: Path) -> None:
        self.bin, self.root, self.port = bin_dir, root, free_port()
        self.data = root / "data"
        self._as_postgres = os.geteuid() == 0
        if self._as_postgres:
            subprocess.run(["chown", "postgres", str(root)], check=True)
        self._run(f"{self.bin / 'initdb'} -D {self.data} -A trust -U postgres >{root / 'initdb.log'} 2>&1")
        self.start()
        subprocess.run([str(self.bin / "psql"), "-h", "127.0.0.1", "-p", str(self.port), "-U", "postgres", "-qc",
                        "CREATE DATABASE resonance_outage"], check=True, capture_output=True)
        self.url = f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/resonance_outage"

    def _run(self, command: str) -> None:
        argv = ["su", "postgres", "-s", "/bin/sh", "-c", command] if self._as_postgres else ["sh", "-c", command]
        subprocess.run(argv, check=True, timeout=120)

    def start(self) -> None:
        options = shlex.quote(f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1 -c fsync=off")
        self._run(f"{self.bin / 'pg_ctl'} -D {self.data} -w -t 60 -l {self.root / 'server.log'} -o {options} "
                  "start >/dev/null")

    def stop(self, mode: str = "immediate") -> None:
        self._run(f"{self.bin / 'pg_ctl'} -D {self.data} -m {mode} -w stop >/dev/null")

    def remove(self) -> None:
        """Stop the server if it runs and delete its files."""
        try:
            self.stop("fast")
        except subprocess.CalledProcessError:
            pass  # already stopped
        shutil.rmtree(self.root, ignore_errors=True)


def cluster_or_skip() -> Cluster:
    """A started cluster in a new directory under /tmp (call ``remove`` after), or skip the test."""
    bin_dir = _server_bin()
    if bin_dir is None:
        pytest.skip("no PostgreSQL server binaries (/usr/lib/postgresql/*/bin)")
    try:
        import psycopg  # noqa: F401
    except ImportError:
        pytest.skip("psycopg is not installed")
    if os.geteuid() == 0:
        if subprocess.run(["id", "postgres"], capture_output=True).returncode != 0:
            pytest.skip("running as root and there is no postgres user to run the server")
    root = Path(tempfile.mkdtemp(prefix="resonance-test-pg-", dir="/tmp"))
    try:
        return Cluster(bin_dir, root)
    except Exception:
        shutil.rmtree(root, ignore_errors=True)
        raise
