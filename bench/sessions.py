"""Session persistence: the log-structured design against a snapshot with every write, in the same run.

Both designs are run side by side (``SESSION_WRITE_MODE=log``, the default, and ``snapshot``, the
earlier design kept as a setting):

* **disk written per single-measurement request** at N = 1,000 and 10,000: the kernel's
  ``write_bytes`` of the server's processes (``/proc/<pid>/io``: bytes sent to the storage layer,
  counted when a page is dirtied), over 200 sequential requests of one client to one worker on
  SQLite (WAL, ``synchronous=FULL``), after 10 requests of warm-up and up to the background
  snapshots and WAL checkpoints they caused; with the server CPU and the median latency;
* **server CPU per single-measurement request** at N = 1,000 under load: 8 client processes on 8
  assets, two workers (the service section's throughput row, whose figure the goal refers to);
* **batch ingest per measurement** (a batch of 100 at N = 5,000 in one request, the answer
  included) against the engine's own update of the same readings in this process, alone and
  with the ``state()`` summary the service records for every reading (its history row);
* **PostgreSQL WAL per single-measurement request** (what a replica is sent), when
  ``RESONANCE_BENCH_POSTGRES_URL`` names a server the bench may create databases on: the
  difference of ``pg_current_wal_lsn()`` over the same 200 requests (the server's whole WAL, so
  nothing else should write to it meanwhile);
* **recovery** of a 10,000-particle session, timed in this process through the service's loader on
  a SQLite file: its snapshot read and restored and the records after it replayed (a full tail of
  ``SNAPSHOT_EVERY`` records under ``log``; none under ``snapshot``).
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

from bench.common import Section, fmt, ms_stats, plate_model, table
from bench.processes import children, cpu_seconds
from bench.service import Server, _asset, _concurrent, _ingest_singles, _measurements

MODES = ("log", "snapshot")
METHOD = "coupling_aware"  # what a component gets without naming a method


def write_bytes(pid: int) -> int:
    """Bytes ``pid`` and its live children caused to be written to storage (``/proc/<pid>/io``)."""
    total = 0
    for p in [pid, *children(pid)]:
        try:
            for line in Path(f"/proc/{p}/io").read_text().splitlines():
                if line.startswith("write_bytes:"):
                    total += int(line.split()[1])
        except OSError:
            continue
    return total


def _env(mode: str, **extra: str) -> dict[str, str]:
    return {"SESSION_WRITE_MODE": mode, **extra}


def _singles(mode: str, n: int, requests: int) -> dict[str, float]:
    """(KiB written, server CPU ms, p50 ms) per single-measurement request, one client, one worker."""
    with Server(env=_env(mode)) as srv, httpx.Client(base_url=srv.base, timeout=120) as client:
        aid = _asset(client, n, METHOD, f"bytes-{mode}-{n}")
        ms = _measurements(4, requests + 10)
        _ingest_singles(client, aid, ms[:10], warmup=10)
        time.sleep(1.0)  # the warm-up's snapshots written
        bytes0, cpu0 = write_bytes(srv.proc.pid), cpu_seconds(srv.proc.pid)
        times = _ingest_singles(client, aid, ms[10:], warmup=0)
        time.sleep(1.5)  # and those the timed requests made due, written off the request path
        written, cpu = write_bytes(srv.proc.pid) - bytes0, cpu_seconds(srv.proc.pid) - cpu0
    return {"kib": written / requests / 1024, "cpu_ms": 1000 * cpu / requests, "p50": ms_stats(times)["median"]}


def _postgres_wal(mode: str, n: int, requests: int, admin_url: str) -> float:
    """KiB of PostgreSQL WAL per single-measurement request (one client, one worker), in a new database."""
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    name = f"resonance_bench_{mode}_{n}"
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}"'))
            conn.execute(text(f'CREATE DATABASE "{name}"'))
        url = make_url(admin_url).set(database=name).render_as_string(hide_password=False)
        with Server(env=_env(mode), database_url=url) as srv, httpx.Client(base_url=srv.base, timeout=120) as client:
            aid = _asset(client, n, METHOD, f"wal-{mode}-{n}")
            ms = _measurements(4, requests + 10)
            _ingest_singles(client, aid, ms[:10], warmup=10)
            time.sleep(1.0)
            with admin.connect() as conn:
                lsn0 = conn.execute(text("SELECT pg_current_wal_lsn()")).scalar()
            _ingest_singles(client, aid, ms[10:], warmup=0)
            time.sleep(1.5)
            with admin.connect() as conn:
                wal = conn.execute(text("SELECT pg_wal_lsn_diff(pg_current_wal_lsn(), :a)"), {"a": lsn0}).scalar()
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    finally:
        admin.dispose()
    return float(wal) / requests / 1024


def _engine_update_ms(n: int, ms: list[dict], method: str) -> tuple[float, float]:
    """ms per ``Estimator.update`` of ``ms`` in this process (the engine alone), and per update with
    the ``state()`` summary the service records for every reading (its history row): best of three."""
    from app.estimation import Estimator

    best, best_with_state = float("inf"), float("inf")
    for _ in range(3):
        for with_state in (False, True):
            est = Estimator.create(model=plate_model(), estimator={"method": method}, n_particles=n, seed=7)
            t0 = time.perf_counter()
            for m in ms:
                est.update(m["cycles"], m["value"])
                if with_state:
                    est.state()
            per = (time.perf_counter() - t0) / len(ms)
            if with_state:
                best_with_state = min(best_with_state, per)
            else:
                best = min(best, per)
    return 1000 * best, 1000 * best_with_state


def _batches(mode: str, n: int, method: str, reps: int) -> float:
    """ms per measurement of batches of 100 readings in one request (median of ``reps``)."""
    per = []
    with Server(env=_env(mode)) as srv, httpx.Client(base_url=srv.base, timeout=120) as client:
        for rep in range(reps):
            aid = _asset(client, n, method, f"batch-{mode}-{rep}")
            ms = _measurements(2 + rep, 100)
            t0 = time.perf_counter()
            client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms}).raise_for_status()
            per.append(1000 * (time.perf_counter() - t0) / len(ms))
    return statistics.median(per)


def _recovery(mode: str, n: int, method: str, reps: int) -> tuple[float, int]:
    """(ms, records replayed) to load a session of ``n`` particles from the database through the
    service's loader: its snapshot (after 40 records) and a full tail (SNAPSHOT_EVERY records, log)."""
    from fastapi.testclient import TestClient

    from app.config import get_settings
    from app.db import session as db_session
    from app.db.migrations import upgrade_to_head
    from app.services import session_store, snapshots

    saved = {k: os.environ.get(k) for k in ("DATABASE_URL", "SESSION_WRITE_MODE", "SNAPSHOT_EVERY", "LOG_LEVEL")}
    with tempfile.TemporaryDirectory(prefix="resonance-bench-") as tmp:
        url = f"sqlite:///{tmp}/recovery.db"
        upgrade_to_head(url)
        os.environ.update(DATABASE_URL=url, SESSION_WRITE_MODE=mode, SNAPSHOT_EVERY="1000000", LOG_LEVEL="WARNING")
        get_settings.cache_clear()
        db_session.get_engine.cache_clear()
        db_session.get_sessionmaker.cache_clear()
        try:
            from app.main import create_app

            every = 32  # the default SNAPSHOT_EVERY: the longest tail the count rule leaves
            with TestClient(create_app()) as client:
                body = {"name": "recovery", "seed": 7, "components": [
                    {"id": "c1", "model": plate_model(), "estimator": {"method": method, "n_particles": n}}]}
                aid = client.post("/v1/assets", json=body).json()["id"]
                ms = _measurements(5, 40 + every)
                client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[:40]}).raise_for_status()
                snapshots.SNAPSHOTTER.shutdown()  # the snapshot at record 40 (log), as at a stop
                client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[40:]}).raise_for_status()
                engine = db_session.get_engine()
                times = []
                for _ in range(reps):
                    session_store.session_cache().clear()
                    with engine.connect() as conn:
                        t0 = time.perf_counter()
                        session_store.load(conn, "default", aid)
                        times.append(time.perf_counter() - t0)
                tail = every if mode == "log" else 0
                session_store.session_cache().clear()
        finally:
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value
            get_settings.cache_clear()
            if db_session.get_engine.cache_info().currsize:
                db_session.get_engine().dispose()
            db_session.get_engine.cache_clear()
            db_session.get_sessionmaker.cache_clear()
    return 1000 * statistics.median(times), tail


def run(quick: bool) -> Section:
    requests, per_client, reps = (40, 20, 2) if quick else (200, 100, 5)
    singles = {(mode, n): _singles(mode, n, requests) for n in (1000, 10_000) for mode in MODES}
    concurrent: dict[str, dict[str, Any]] = {}
    for mode in MODES:
        with Server(2, env=_env(mode)) as srv:
            concurrent[mode] = _concurrent(srv, "pf", per_client, 1000, "processes")
    pg_url = os.environ.get("RESONANCE_BENCH_POSTGRES_URL")
    wal = ({(mode, n): _postgres_wal(mode, n, requests, pg_url) for n in (1000, 10_000) for mode in MODES}
           if pg_url else {})
    engine_ms, engine_state_ms = _engine_update_ms(5000, _measurements(2, 100), "pf")
    batch = {mode: _batches(mode, 5000, "pf", reps) for mode in MODES}
    recovery = {(mode, method): _recovery(mode, 10_000, method, reps) for method in ("pf", METHOD)
                for mode in MODES}

    rows, summary = [], []
    for n in (1000, 10_000):
        log, snap = singles[("log", n)], singles[("snapshot", n)]
        rows.append([f"disk written per single-measurement request, `{METHOD}`, N = {n:,} (KiB)",
                     log["kib"], snap["kib"], "≤ 4"])
        summary.append(f"sessions bytes/request {METHOD} N={n:,}: log {fmt(log['kib'])} KiB, "
                       f"snapshot {fmt(snap['kib'])} KiB")
    for n in (1000, 10_000):
        if wal:
            rows.append([f"PostgreSQL WAL per single-measurement request, `{METHOD}`, N = {n:,} (KiB)",
                         wal[("log", n)], wal[("snapshot", n)], "–"])
            summary.append(f"sessions PostgreSQL WAL/request {METHOD} N={n:,}: log {fmt(wal[('log', n)])} KiB, "
                           f"snapshot {fmt(wal[('snapshot', n)])} KiB")
        else:
            rows.append([f"PostgreSQL WAL per single-measurement request, N = {n:,}",
                         "not measured (RESONANCE_BENCH_POSTGRES_URL unset)", "", "–"])
    for n in (1000, 10_000):
        log, snap = singles[("log", n)], singles[("snapshot", n)]
        rows.append([f"server CPU per single-measurement request, one client, `{METHOD}`, N = {n:,} (ms)",
                     log["cpu_ms"], snap["cpu_ms"], "–"])
        rows.append([f"p50 of a single-measurement request, one client, `{METHOD}`, N = {n:,} (ms)",
                     log["p50"], snap["p50"], "–"])
    cpu = {mode: 1000 / max(concurrent[mode]["per_core"], 1e-9) for mode in MODES}
    rows.append(["server CPU per request, `pf`, N = 1,000, 8 clients, 2 workers (ms)", cpu["log"], cpu["snapshot"],
                 "≤ 1.2"])
    rows.append(["its p50 (ms)", concurrent["log"]["lat"]["median"], concurrent["snapshot"]["lat"]["median"], "–"])
    summary.append(f"sessions CPU/request pf N=1,000 8 clients 2 workers: log {fmt(cpu['log'])} ms, "
                   f"snapshot {fmt(cpu['snapshot'])} ms")
    rows.append(["batch of 100, `pf`, N = 5,000: per measurement (ms)", batch["log"], batch["snapshot"], "–"])
    rows.append([f"… against the engine's own update ({fmt(engine_ms)} ms)", batch["log"] / engine_ms,
                 batch["snapshot"] / engine_ms, "≤ 1.5×"])
    rows.append([f"… against the engine's update with the state summary of each reading's history row "
                 f"({fmt(engine_state_ms)} ms)", batch["log"] / engine_state_ms, batch["snapshot"] / engine_state_ms,
                 "–"])
    summary.append(f"sessions batch100 pf N=5,000 per measurement: log {fmt(batch['log'])} ms "
                   f"({fmt(batch['log'] / engine_ms)}× the engine's {fmt(engine_ms)} ms, "
                   f"{fmt(batch['log'] / engine_state_ms)}× with its state summary), snapshot "
                   f"{fmt(batch['snapshot'])} ms ({fmt(batch['snapshot'] / engine_ms)}×)")
    for method in ("pf", METHOD):
        (log_ms, tail), (snap_ms, _) = recovery[("log", method)], recovery[("snapshot", method)]
        rows.append([f"recovery of a session, `{method}`, N = 10,000: snapshot + {tail} records (log), "
                     "snapshot alone (snapshot) (ms)", log_ms, snap_ms, "–"])
        summary.append(f"sessions recovery {method} N=10,000: log {fmt(log_ms)} ms (snapshot + {tail} records), "
                       f"snapshot {fmt(snap_ms)} ms")
    body = "\n\n".join([
        __doc__.split("\n\n", 1)[1].strip(),
        table(["figure", "`log`", "`snapshot`", "goal"], rows),
    ])
    return Section("Session persistence", body, summary, headline=summary)
