"""Service speed (issue §2): a real server on loopback driven by HTTP clients.

The server runs as a subprocess as ``make run`` starts it (``python -m app.serve``: uvicorn, one
worker; the concurrent series again with two, each new connection given to the least-loaded
worker, as ``make run`` serves on two cores) on 127.0.0.1 and a free port, with a
fresh SQLite database in a temporary directory migrated by Alembic first. Measured:
single-measurement ingest p50/p99 at N = 1,000 and 5,000 (``pf`` and the default
``coupling_aware``) from one httpx client, a batch of 100, 8 concurrent clients on 8 assets (8
client processes; once more as 8 httpx threads of this process, the earlier harness), ``GET /rul`` latency, and
throughput in measurements per second per core (measurements divided by the CPU seconds of the
server and its workers, read from /proc).  Request counts are bounded; the server is stopped at the end.
"""

from __future__ import annotations

import http.client
import json
import multiprocessing
import os
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx

from bench.common import REPO, Section, fmt, ms_stats, plate_model, simulate_path, table
from bench.processes import children, cpu_seconds, free_port


class Server:
    """``python -m app.serve`` on loopback with a temporary, migrated SQLite database (or the empty
    database at ``database_url``)."""

    def __init__(self, workers: int = 1, env: dict[str, str] | None = None, database_url: str | None = None) -> None:
        self.workers = workers
        self.env = env or {}
        self.tmp = tempfile.TemporaryDirectory(prefix="resonance-bench-")
        self.url = database_url or f"sqlite:///{self.tmp.name}/bench.db"
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> "Server":
        from app.db.migrations import upgrade_to_head

        upgrade_to_head(self.url)
        env = {k: v for k, v in os.environ.items() if k != "PHM_API_KEYS"}
        metrics_dir = Path(self.tmp.name) / "metrics"  # as `make run` serves: metrics summed over workers
        metrics_dir.mkdir()
        env.update(DATABASE_URL=self.url, LOG_LEVEL="WARNING", PROMETHEUS_MULTIPROC_DIR=str(metrics_dir), **self.env)
        self.log = open(Path(self.tmp.name) / "server.log", "wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.serve", "--host", "127.0.0.1", "--port", str(self.port),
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
        if len(children(self.proc.pid)) < self.workers:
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
            for c, y in list(zip(p.cycles, p.measured, strict=True))[:count]]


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
        batch, cpu0 = [], cpu_seconds(srv.proc.pid)
        for rep in range(3 if quick else 5):
            aid = _asset(client, 5000, "pf", f"batch-{rep}")
            ms = _measurements(2 + rep, 100)
            t0 = time.perf_counter()
            client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms}).raise_for_status()
            batch.append(time.perf_counter() - t0)
        batch_cpu = cpu_seconds(srv.proc.pid) - cpu0
        st = ms_stats(batch)
        conc_rows.append(["`pf`, batches of 100 (N = 5,000, one client)", 100 * len(batch) / sum(batch),
                          100 * len(batch) / max(batch_cpu, 1e-9), batch_cpu, "–", "–"])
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
            summary.append(f"service {path.rsplit('/', 1)[1]} N=10,000: p50 {fmt(st['median'])} ms, "
                           f"p99 {fmt(st['p99'])} ms")
    for workers, n, clients in ((1, 1000, "processes"), (2, 1000, "processes"), (2, 5000, "processes"),
                                (2, 5000, "threads")):
        with Server(workers) as srv:
            for method in ("pf", "coupling_aware"):
                conc = _concurrent(srv, method, n_conc, n, clients)
                setting = f"N = {n:,}, {_plural(workers, 'worker')}"
                who = "8 clients" if clients == "processes" else "8 httpx client threads"
                rows.append([f"{who} × 8 assets, `{method}`, {setting}", conc["lat"]["median"],
                             conc["lat"]["p90"], conc["lat"]["p99"], conc["lat"]["n"]])
                key = "concurrent8" if clients == "processes" else "concurrent8-threads"
                summary.append(f"service {key} {method} N={n:,} workers={workers}: "
                               f"p50 {fmt(conc['lat']['median'])} ms, p99 {fmt(conc['lat']['p99'])} ms, "
                               f"{conc['rate']:.0f} meas/s, {conc['per_core']:.0f} meas/s per CPU-second"
                               + ("" if conc["split"] is None else
                                  f", connections per worker {'+'.join(map(str, conc['split']))}"))
                split = "–" if conc["split"] is None else " + ".join(map(str, conc["split"]))
                conc_rows.append([f"`{method}`, {who} × 8 assets (single measurements), {setting}",
                                  conc["rate"], conc["per_core"], conc["cpu"], conc["client_ms"], split])
    body = "\n\n".join([
        "`python -m app.serve` on 127.0.0.1, as `make run` starts it (uvicorn, one worker; the concurrent "
        "rows also with two, `--workers 2`, one per core as `make run` starts them here, each new "
        "connection given to the worker with the fewest), "
        "SQLite (WAL, `synchronous=FULL`) in a temporary directory, clients on the same "
        "machine (so client and server share the cores). The An–Choi–Kim plate, a reading every 5 cycles; "
        "the first 5 requests of each single-ingest series and of each concurrent client are warm-up "
        "(concurrent clients are connected before the clock starts). Latency is the full request "
        "round trip, including the commit of the readings (with the default `SESSION_WRITE_MODE=log`: "
        "the readings, their history rows and, every 32 records, the session snapshot written off the "
        "request path). "
        "The single-client rows use one httpx client. The concurrent clients are 8 processes, each "
        "with one keep-alive connection (the standard library's `http.client`), as 8 independent "
        "clients would be; the last two rows repeat N = 5,000 with the earlier harness, 8 httpx "
        "clients in threads of one process, whose own CPU (last column below) takes a large share of "
        "the two cores.",
        table(["request", "p50 (ms)", "p90 (ms)", "p99 (ms)", "requests"], rows),
        "**Throughput**: measurements per second of wall time, and per CPU-second of the server process "
        "(= per core; the user + system time of the server and its workers from /proc), and the CPU "
        "the clients used per request. The clients run on the same two cores, so wall rates "
        "understate what a dedicated server does. The last column is how the 8 client processes' "
        "keep-alive connections fell on the server's processes (each stays with the worker it was "
        "given, and a worker serves on about one core):",
        table(["load", "meas/s (wall)", "meas/s per core", "server CPU s", "client CPU ms/request",
               "connections per worker"], conc_rows),
    ])
    head = [s for s in summary if "ingest" in s or "rul N" in s or "state N" in s or "concurrent8 " in s]
    return Section("Service speed", body, summary, headline=head)


#: Requests per client of the concurrent series that are warm-up, not timed.
CONC_WARMUP = 5


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _client_process(port: int, asset_id: str, bodies: list[bytes], warmup: int,
                    start: Any, results: Any) -> None:
    """One concurrent client: its own process and keep-alive connection (stdlib ``http.client``).

    Round trips are timed from the request being sent to the response being read; the bodies
    are encoded beforehand. Puts ``("port", its local port)`` once connected, then
    ``(latencies, client CPU seconds)`` or ``("error", text)``.
    """
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
    conn.request("GET", "/healthz")
    conn.getresponse().read()
    results.put(("port", conn.sock.getsockname()[1]))  # which worker took it: _connections_per_worker
    start.wait()
    before = resource.getrusage(resource.RUSAGE_SELF)
    path, headers = f"/v1/assets/{asset_id}/measurements", {"Content-Type": "application/json"}
    times = []
    for k, body in enumerate(bodies):
        t0 = time.perf_counter()
        conn.request("POST", path, body, headers)
        response = conn.getresponse()
        text = response.read()
        dt = time.perf_counter() - t0
        if response.status != 200:
            results.put(("error", f"ingest failed: {response.status} {text[:200]!r}"))
            return
        if k >= warmup:
            times.append(dt)
    conn.close()
    after = resource.getrusage(resource.RUSAGE_SELF)
    results.put((times, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime))


def _concurrent(srv: Server, method: str, per_client: int, n: int = 1000, clients: str = "processes") -> dict:
    """8 clients, each with its own asset and connection, posting single measurements.

    ``clients="processes"``: 8 client processes on the stdlib HTTP client, as 8 independent
    clients would be (their CPU is measured and reported: on this machine they share the
    server's cores). ``"threads"``: 8 httpx clients in threads of the bench process, the
    earlier harness, whose GIL-bound clients use about as much CPU as the server.
    Steady state: the clients connect before the clock starts, and each client's first 5
    requests are warm-up (first load of the session into the worker's cache), not counted.
    The assets are created on connections closed after each answer, so that the workers hold
    the clients' connections alone (the server places each new connection on the worker with
    the fewest).
    """
    with httpx.Client(base_url=srv.base, timeout=120, headers={"Connection": "close"}) as setup:
        assets = [_asset(setup, n, method, f"conc-{method}-{n}-{clients}-{i}") for i in range(8)]
    streams = [_measurements(10 + i, per_client + CONC_WARMUP) for i in range(8)]
    split = None
    if clients == "threads":
        lat, client_cpu, cpu, wall = _threads(srv, assets, streams)
    else:
        lat, client_cpu, cpu, wall, split = _processes(srv, assets, streams)
    total = 8 * (per_client + CONC_WARMUP)
    return {"lat": ms_stats(lat), "rate": total / wall, "per_core": total / max(cpu, 1e-9), "cpu": cpu,
            "client_ms": 1000 * client_cpu / total, "split": split}


def _processes(srv: Server, assets: list[str], streams: list[list[dict]]
               ) -> tuple[list[float], float, float, float]:
    ctx = multiprocessing.get_context("spawn")
    start, results = ctx.Barrier(len(assets) + 1), ctx.Queue()
    procs = [ctx.Process(target=_client_process,
                         args=(srv.port, aid, [json.dumps({"measurements": [m]}).encode() for m in ms],
                               CONC_WARMUP, start, results))
             for aid, ms in zip(assets, streams, strict=True)]
    for p in procs:
        p.start()
    ports = [results.get(timeout=120)[1] for _ in procs]  # every client connected, none started
    split = _connections_per_worker(srv, ports)
    start.wait(timeout=120)
    cpu0, t0 = cpu_seconds(srv.proc.pid), time.perf_counter()
    outcomes = [results.get(timeout=600) for _ in procs]
    wall, cpu = time.perf_counter() - t0, cpu_seconds(srv.proc.pid) - cpu0
    for p in procs:
        p.join()
    errors = [o[1] for o in outcomes if o[0] == "error"]
    if errors:
        raise RuntimeError(errors[0])
    return [t for times, _ in outcomes for t in times], sum(c for _, c in outcomes), cpu, wall, split


def _connections_per_worker(srv: Server, client_ports: list[int]) -> list[int] | None:
    """How many of the clients' connections each server process holds, most first (None off Linux).

    Keep-alive connections stay with the worker that was given them, so this split sets how the
    load falls on the workers. Read from /proc: the server-side socket of each client port
    (/proc/net/tcp) and the process whose descriptors include it.
    """
    try:
        inodes = set()
        for table_path in ("/proc/net/tcp", "/proc/net/tcp6"):
            for line in Path(table_path).read_text().splitlines()[1:]:
                fields = line.split()
                local, remote, inode = fields[1], fields[2], fields[9]
                if int(local.rsplit(":", 1)[1], 16) == srv.port and int(remote.rsplit(":", 1)[1], 16) in client_ports:
                    inodes.add(f"socket:[{inode}]")
        counts = []
        for pid in [srv.proc.pid, *children(srv.proc.pid)]:
            fds = Path(f"/proc/{pid}/fd")
            held = sum(1 for fd in fds.iterdir() if _link(fd) in inodes)
            if held:
                counts.append(held)
    except OSError:
        return None
    return sorted(counts, reverse=True)


def _link(path: Path) -> str:
    try:
        return os.readlink(path)
    except OSError:
        return ""


def _threads(srv: Server, assets: list[str], streams: list[list[dict]]
             ) -> tuple[list[float], float, float, float]:
    lat: list[float] = []
    lock = threading.Lock()
    start = threading.Barrier(len(assets) + 1)

    def worker(i: int) -> None:
        with httpx.Client(base_url=srv.base, timeout=120) as c:
            c.get("/healthz").raise_for_status()
            start.wait()
            t = _ingest_singles(c, assets[i], streams[i], warmup=CONC_WARMUP)
        with lock:
            lat.extend(t)

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(len(assets))]
    for t in threads:
        t.start()
    start.wait()
    own0 = time.process_time()
    cpu0, t0 = cpu_seconds(srv.proc.pid), time.perf_counter()
    for t in threads:
        t.join()
    wall, cpu = time.perf_counter() - t0, cpu_seconds(srv.proc.pid) - cpu0
    return lat, time.process_time() - own0, cpu, wall
