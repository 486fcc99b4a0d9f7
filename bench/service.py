"""Service speed (issue §2): a real uvicorn server on loopback driven by httpx.

The server runs as a subprocess (``python -m uvicorn app.main:app``, one worker; the concurrent
series again with two, as ``make run`` serves on two cores) on 127.0.0.1 and a free port, with a
fresh SQLite database in a temporary directory migrated by Alembic first. Measured:
single-measurement ingest p50/p99 at N = 1,000 and 5,000 (``pf`` and the default
``coupling_aware``), a batch of 100, 8 concurrent clients on 8 assets, ``GET /rul`` latency, and
throughput in measurements per second per core (measurements divided by the CPU seconds of the
server and its workers, read from /proc).  Request counts are bounded; the server is stopped at the end.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

from bench.common import REPO, Section, fmt, ms_stats, plate_model, simulate_path, table


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of ``pid`` and its live child processes (uvicorn's workers)."""
    total = 0.0
    for p in [pid, *_children(pid)]:
        try:
            fields = Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return total


def _children(pid: int) -> list[int]:
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


class Server:
    """A uvicorn subprocess on loopback with a temporary, migrated SQLite database."""

    def __init__(self, workers: int = 1) -> None:
        self.workers = workers
        self.tmp = tempfile.TemporaryDirectory(prefix="resonance-bench-")
        self.url = f"sqlite:///{self.tmp.name}/bench.db"
        self.port = _free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> "Server":
        from app.db.migrations import upgrade_to_head

        upgrade_to_head(self.url)
        env = {k: v for k, v in os.environ.items() if k != "PHM_API_KEYS"}
        metrics_dir = Path(self.tmp.name) / "metrics"  # as `make run` serves: metrics summed over workers
        metrics_dir.mkdir()
        env.update(DATABASE_URL=self.url, LOG_LEVEL="WARNING", PROMETHEUS_MULTIPROC_DIR=str(metrics_dir))
        self.log = open(Path(self.tmp.name) / "server.log", "wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1", "--port", str(self.port),
             "--log-level", "warning", "--no-access-log", "--workers", str(self.workers)],
            cwd=REPO, env=env, stdout=self.log, stderr=self.log)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if httpx.get(self.base + "/healthz", timeout=1).status_code == 200 and self._workers_up():
                    return self
            except httpx.HTTPError:
                time.sleep(0.2)
        self.__exit__()
        raise RuntimeError("the server did not start within 60 s")

    def _workers_up(self) -> bool:
        """With several workers, all of them have started and had time to import the app."""
        if self.workers == 1:
            return True
        if len(_children(self.proc.pid)) < self.workers:
            return False
        time.sleep(3.0)
        return True

    def __exit__(self, *exc) -> None:
        if self.proc is not None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        self.log.close()
        self.tmp.cleanup()


def _asset(client: httpx.Client, n: int, method: str, name: str) -> str:
    body = {"name": name, "seed": 7, "components": [
        {"id": "c1", "model": plate_model(), "estimator": {"method": method, "n_particles": n}}]}
    r = client.post("/v1/assets", json=body)
    r.raise_for_status()
    return r.json()["id"]


def _measurements(seed: int, count: int) -> list[dict]:
    """An An–Choi–Kim path read every 5 cycles (up to ~600 readings before failure)."""
    p = simulate_path(seed, 0.001, step=5.0)
    return [{"component": "c1", "cycles": float(c), "value": float(y)}
            for c, y in list(zip(p.cycles, p.measured))[:count]]


def _ingest_singles(client: httpx.Client, aid: str, ms: list[dict], warmup: int = 5) -> list[float]:
    times = []
    for k, m in enumerate(ms):
        t0 = time.perf_counter()
        r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": [m]})
        dt = time.perf_counter() - t0
        if r.status_code != 200:
            raise RuntimeError(f"ingest failed: {r.status_code} {r.text[:200]}")
        if k >= warmup:
            times.append(dt)
    return times


def run(quick: bool) -> Section:
    n_single, n_conc, n_rul = (40, 10, 30) if quick else (300, 100, 200)
    rows, summary, conc_rows = [], [], []
    with Server() as srv, httpx.Client(base_url=srv.base, timeout=120) as client:
        for method in ("pf", "coupling_aware"):
            for n in (1000, 5000):
                aid = _asset(client, n, method, f"single-{method}-{n}")
                st = ms_stats(_ingest_singles(client, aid, _measurements(1, n_single + 5)))
                rows.append([f"single measurement, `{method}`, N = {n:,}", st["median"], st["p90"], st["p99"], st["n"]])
                summary.append(f"service ingest {method} N={n:,}: p50 {fmt(st['median'])} ms, p99 {fmt(st['p99'])} ms")
        batch, cpu0 = [], _cpu_seconds(srv.proc.pid)
        for rep in range(3 if quick else 5):
            aid = _asset(client, 5000, "pf", f"batch-{rep}")
            ms = _measurements(2 + rep, 100)
            t0 = time.perf_counter()
            client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms}).raise_for_status()
            batch.append(time.perf_counter() - t0)
        batch_cpu = _cpu_seconds(srv.proc.pid) - cpu0
        st = ms_stats(batch)
        conc_rows.append(["`pf`, batches of 100 (N = 5,000, one client)", 100 * len(batch) / sum(batch),
                          100 * len(batch) / max(batch_cpu, 1e-9), batch_cpu])
        rows.append(["batch of 100, `pf`, N = 5,000", st["median"], st["p90"], st["p99"], st["n"]])
        summary.append(f"service batch100 pf N=5,000: median {fmt(st['median'])} ms "
                       f"({fmt(st['median'] / 100)} ms per measurement)")
        aid = _asset(client, 10_000, "pf", "rul")
        _ingest_singles(client, aid, _measurements(3, 20), warmup=0)
        for path, label in ((f"/v1/assets/{aid}/rul", "`GET /rul` (quadrature), N = 10,000"),
                            (f"/v1/assets/{aid}/state", "`GET /state`, N = 10,000")):
            times = []
            for _ in range(n_rul):
                t0 = time.perf_counter()
                client.get(path).raise_for_status()
                times.append(time.perf_counter() - t0)
            st = ms_stats(times)
            rows.append([label, st["median"], st["p90"], st["p99"], st["n"]])
            summary.append(f"service {path.rsplit('/', 1)[1]} N=10,000: p50 {fmt(st['median'])} ms, p99 {fmt(st['p99'])} ms")
    for workers, n in ((1, 1000), (2, 1000), (2, 5000)):
        with Server(workers) as srv, httpx.Client(base_url=srv.base, timeout=120) as client:
            for method in ("pf", "coupling_aware"):
                conc = _concurrent(srv, client, method, n_conc, n)
                setting = f"N = {n:,}, {_plural(workers, 'worker')}"
                rows.append([f"8 clients × 8 assets, `{method}`, {setting}", conc["lat"]["median"],
                             conc["lat"]["p90"], conc["lat"]["p99"], conc["lat"]["n"]])
                summary.append(f"service concurrent8 {method} N={n:,} workers={workers}: "
                               f"p50 {fmt(conc['lat']['median'])} ms, p99 {fmt(conc['lat']['p99'])} ms, "
                               f"{conc['rate']:.0f} meas/s, {conc['per_core']:.0f} meas/s per CPU-second")
                conc_rows.append([f"`{method}`, 8 clients × 8 assets (single measurements), {setting}",
                                  conc["rate"], conc["per_core"], conc["cpu"]])
    body = "\n\n".join([
        "uvicorn on 127.0.0.1 (one worker; the concurrent rows also with two, `--workers 2`, one per core as "
        "`make run` starts them here), "
        "SQLite (WAL, `synchronous=FULL`) in a temporary directory, httpx clients on the same "
        "machine (so client and server share the cores). The An–Choi–Kim plate, a reading every 5 cycles; "
        "the first 5 requests of each single-ingest series and of each concurrent client are warm-up (concurrent clients are connected before the clock starts). Latency is the full request "
        "round trip, including the session snapshot written to the database with every batch.",
        table(["request", "p50 (ms)", "p90 (ms)", "p99 (ms)", "requests"], rows),
        "**Throughput**: measurements per second of wall time, and per CPU-second of the server process "
        "(= per core; the user + system time of the server and its workers from /proc). The clients are threads of the bench "
        "process, on the same two cores, so wall rates understate what a dedicated server does:",
        table(["load", "meas/s (wall)", "meas/s per core", "server CPU s"], conc_rows),
    ])
    head = [s for s in summary if "ingest" in s or "rul N" in s or "state N" in s or "concurrent8" in s]
    return Section("Service speed", body, summary, headline=head)


#: Requests per client of the concurrent series that are warm-up, not timed.
CONC_WARMUP = 5


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _concurrent(srv: Server, client: httpx.Client, method: str, per_client: int, n: int = 1000) -> dict:
    """8 threads, each its own httpx client and asset, posting single measurements.

    Steady state, as for the single-ingest series: the clients are built and connected
    before the clock starts, and each client's first 5 requests are warm-up (connection,
    first load of the session into the worker's cache) and not counted.
    """
    assets = [_asset(client, n, method, f"conc-{method}-{n}-{i}") for i in range(8)]
    lat: list[float] = []
    lock = threading.Lock()
    start = threading.Barrier(9)

    def worker(i: int) -> None:
        with httpx.Client(base_url=srv.base, timeout=120) as c:
            c.get("/healthz").raise_for_status()
            start.wait()
            t = _ingest_singles(c, assets[i], _measurements(10 + i, per_client + CONC_WARMUP), warmup=CONC_WARMUP)
        with lock:
            lat.extend(t)

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    start.wait()
    cpu0, t0 = _cpu_seconds(srv.proc.pid), time.perf_counter()
    for t in threads:
        t.join()
    wall, cpu = time.perf_counter() - t0, _cpu_seconds(srv.proc.pid) - cpu0
    total = 8 * (per_client + CONC_WARMUP)
    return {"lat": ms_stats(lat), "rate": total / wall, "per_core": total / max(cpu, 1e-9), "cpu": cpu}
