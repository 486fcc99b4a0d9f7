"""``python -m bench.load.run`` (``make load``): the Locust load test against the service as
``make run`` starts it, with its checks and its figures.

For each backend (SQLite always; PostgreSQL when ``RESONANCE_LOAD_POSTGRES_URL`` is set, or when
PostgreSQL's binaries are installed and a throw-away cluster can be started on loopback the way
``.ci/run`` does):

1. migrate the database (``alembic upgrade head``; for SQLite a fresh file in a temporary
   folder), seed the steam-turbine example and start ``python -m app.serve`` on 127.0.0.1 and a
   free port with ``make run``'s worker count, log level and per-process metrics folder;
2. run ``locust -f bench/load/locustfile.py --headless -u USERS -r RATE -t SECONDSs`` against it
   (the locustfile creates or reuses the assets and writes a ledger of what was acknowledged);
3. read every asset's stored measurements back over the API and reconcile them with the ledger:
   zero lost, zero doubled; count the 5xx answers (as the clients saw them, and the server's
   ``resonance_http_requests_total``): zero;
4. stop the server, print the per-route figures (requests/s, p50, p99) and the checks.

At the full setting (50 users, 60 s, 200 assets) the figures replace the "Load test (Locust)"
section of docs/benchmarks.md (``--doc`` for another file or a shorter run, ``--no-doc`` not to
write); the raw results go to bench/out/load/. The exit status is non-zero when a check fails.
"""

from __future__ import annotations

import argparse
import csv
import datetime as dt
import glob
import json
import os
import resource
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

from bench.load import plan
from bench.load.results import (
    Reading,
    as_reading,
    reconcile,
    render_section,
    replace_section,
    route_rows,
    route_table,
)
from bench.processes import children, cpu_seconds, free_port

REPO = plan.REPO
LOCUSTFILE = Path(__file__).resolve().with_name("locustfile.py")
DOC = REPO / "docs" / "benchmarks.md"
OUT = REPO / "bench" / "out" / "load"
FULL = {"users": 50, "seconds": 60, "assets": 200}
PY = sys.executable


def default_workers() -> int:
    """``make run``'s worker count: one per core, at most 4."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return min(4, cores)


# --- PostgreSQL -----------------------------------------------------------------------------

class ThrowawayPostgres:
    """A PostgreSQL cluster in a temporary folder on 127.0.0.1, as ``.ci/run`` starts one
    (``initdb -A trust``, ``pg_ctl start``; as the ``postgres`` user when run as root), with the
    server's default settings otherwise (fsync on)."""

    def __init__(self) -> None:
        bins = sorted(glob.glob("/usr/lib/postgresql/*/bin"),
                      key=lambda p: [int(x) if x.isdigit() else 0 for x in Path(p).parent.name.split(".")])
        self.bin = Path(bins[-1]) if bins else None
        self.dir: Path | None = None
        self.port = free_port()
        self.url = f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/resonance_load"
        self.version = ""

    def available(self) -> bool:
        return self.bin is not None and (self.bin / "initdb").is_file() and (self.bin / "pg_ctl").is_file()

    def _as_owner(self, command: str) -> list[str]:
        if os.geteuid() == 0:
            return ["su", "postgres", "-s", "/bin/sh", "-c", command]
        return ["sh", "-c", command]

    def start(self) -> str:
        """Start it; returns why it could not start (empty when it runs)."""
        if not self.available():
            return "no PostgreSQL binaries under /usr/lib/postgresql/*/bin"
        if os.geteuid() == 0:
            try:
                import pwd

                pwd.getpwnam("postgres")
            except KeyError:
                return "running as root and there is no postgres user to run the server"
        self.dir = Path(tempfile.mkdtemp(prefix="resonance-load-pg."))
        if os.geteuid() == 0:
            shutil.chown(self.dir, user="postgres")
        d, b = shlex.quote(str(self.dir)), self.bin
        steps = [
            self._as_owner(f"'{b}/initdb' -D {d}/data -A trust -U postgres >{d}/initdb.log 2>&1"),
            self._as_owner(f"'{b}/pg_ctl' -D {d}/data -w -t 60 -l {d}/server.log "
                           f"-o \"-p {self.port} -k {d} -c listen_addresses=127.0.0.1\" start >/dev/null"),
            [str(b / "psql"), "-h", "127.0.0.1", "-p", str(self.port), "-U", "postgres", "-qc",
             "CREATE DATABASE resonance_load"],
        ]
        for step in steps:
            done = subprocess.run(step, capture_output=True, text=True, timeout=120, check=False)
            if done.returncode != 0:
                self.stop()
                return f"{' '.join(step[:1])} failed: {(done.stderr or done.stdout).strip()[:300]}"
        out = subprocess.run([str(b / "postgres"), "--version"], capture_output=True, text=True, check=False)
        self.version = out.stdout.strip().replace("postgres (PostgreSQL) ", "")
        return ""

    def stop(self) -> None:
        if self.dir is None:
            return
        if (self.dir / "data" / "postmaster.pid").exists():
            subprocess.run(self._as_owner(f"'{self.bin}/pg_ctl' -D {shlex.quote(str(self.dir))}/data -m fast stop "
                                          ">/dev/null 2>&1"), timeout=120, check=False)
        shutil.rmtree(self.dir, ignore_errors=True)
        self.dir = None


# --- the service ----------------------------------------------------------------------------

class Service:
    """``python -m app.serve`` as ``make run`` starts it, on 127.0.0.1 and a free port."""

    def __init__(self, url: str, workers: int, folder: Path, log_level: str) -> None:
        self.url, self.workers, self.folder, self.log_level = url, workers, folder, log_level
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.proc: subprocess.Popen | None = None
        self.log_path = folder / "server.log"
        metrics = folder / "metrics"
        metrics.mkdir(exist_ok=True)
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("PHM_API_KEYS")}
        self.env.update(DATABASE_URL=url, LOG_LEVEL=log_level.upper(), PROMETHEUS_MULTIPROC_DIR=str(metrics))

    def prepare(self) -> None:
        """``make migrate`` and the seeding step of ``make run``."""
        for cmd in ([PY, "-m", "alembic", "upgrade", "head"],
                    [PY, "-m", "app.seed", str(plan.SYSTEM_EXAMPLE)]):
            done = subprocess.run(cmd, cwd=REPO, env=self.env, capture_output=True, text=True, timeout=300,
                                  check=False)
            if done.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd[2:])} failed:\n{done.stderr[-2000:]}")

    def __enter__(self) -> Service:
        import httpx

        self.log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(
            [PY, "-m", "app.serve", "--host", "127.0.0.1", "--port", str(self.port),
             "--workers", str(self.workers), "--log-level", self.log_level.lower()],
            cwd=REPO, env=self.env, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                break
            try:
                if httpx.get(self.base + "/healthz", timeout=2).status_code == 200 and (
                        self.workers == 1 or len(children(self.proc.pid)) >= self.workers):
                    time.sleep(2.0 if self.workers > 1 else 0.0)  # every worker has imported the app
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.25)
        self.__exit__()
        raise RuntimeError(f"the service did not start; see {self.log_path}:\n{self.log_path.read_text()[-2000:]}")

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=40)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if not self.log.closed:
            self.log.close()


def server_five_xx(base: str) -> tuple[int, int]:
    """5xx answers of HTTP routes counted by the server itself (``resonance_http_requests_total``,
    all workers), and the WebSocket sessions it counted under a 5xx status.

    A WebSocket session sends no HTTP response start, so its label keeps the counter's default
    status; its messages' outcomes are the clients' count.
    """
    import httpx

    text = httpx.get(base + "/metrics", timeout=30).text
    http, ws = 0.0, 0.0
    for line in text.splitlines():
        if line.startswith("resonance_http_requests_total{") and 'status="5' in line:
            n = float(line.rsplit(" ", 1)[1])
            if 'method="WS"' in line:
                ws += n
            else:
                http += n
    return int(http), int(ws)


def stored_measurements(base: str, asset_ids: list[str], patience_s: float = 180.0) -> list[Reading]:
    """Every stored (not retracted) measurement of the assets, read back page by page.

    A page answered 503 or not at all is asked again on a new connection (which the service
    may give to another worker) until ``patience_s`` have passed without one page read.
    """
    import httpx

    out: list[Reading] = []
    client = httpx.Client(base_url=base, timeout=60)
    try:
        for aid in asset_ids:
            offset, since = 0, time.monotonic()
            while True:
                try:
                    r = client.get(f"/v1/assets/{aid}/measurements", params={"limit": 1000, "offset": offset})
                    if r.status_code == 503:
                        raise httpx.HTTPStatusError("503", request=r.request, response=r)
                    r.raise_for_status()
                except (httpx.TransportError, httpx.HTTPStatusError) as exc:
                    if time.monotonic() - since > patience_s or (
                            isinstance(exc, httpx.HTTPStatusError) and exc.response.status_code != 503):
                        raise RuntimeError(f"could not read the measurements of asset {aid} back: {exc}") from exc
                    client.close()
                    time.sleep(1.0)
                    client = httpx.Client(base_url=base, timeout=60)
                    continue
                page = r.json()
                out += [Reading(aid, m.get("id"), m["component"], float(m["cycles"]), float(m["value"]))
                        for m in page["items"]]
                offset, since = offset + len(page["items"]), time.monotonic()
                if not page["items"] or offset >= page["total"]:
                    break
    finally:
        client.close()
    return out


def server_problems(log_path: Path, limit: int = 4) -> list[str]:
    """The service's warnings and errors during the run, distinct by message (with counts), the
    open-service warning aside."""
    seen: Counter[str] = Counter()
    try:
        lines = log_path.read_text(errors="replace").splitlines()
    except OSError:
        return []
    for line in lines:
        text = ""
        if line.startswith("{"):
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if rec.get("level") in ("WARNING", "ERROR", "CRITICAL") and "PHM_API_KEYS" not in rec.get("msg", ""):
                text = f"{rec['level']} {rec.get('logger', '')}: {rec.get('msg', '')}"
        elif line.startswith(("WARNING:", "ERROR:", "CRITICAL:")):
            text = line
        if text:
            seen[text.split(" (Background on this error")[0][:240]] += 1
    return [f"{msg} (×{n})" for msg, n in seen.most_common(limit)]


# --- one run --------------------------------------------------------------------------------

def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def read_ledger(folder: Path) -> dict[str, Any]:
    """The ledger the Locust process wrote (one process: the users are numbered within it)."""
    files = sorted(folder.glob("ledger-*.json"))
    if len(files) != 1:
        raise RuntimeError(f"expected one ledger in {folder}, found {len(files)}: did Locust run?")
    ledger = json.loads(files[0].read_text())
    ledger["status"] = {key: Counter(codes) for key, codes in ledger["status"].items()}
    return ledger


def five_xx_by_route(status: dict[str, Counter]) -> dict[str, int]:
    out: Counter[str] = Counter()
    for key, codes in status.items():
        route = key.removesuffix(" [line]")
        out[route] += sum(n for code, n in codes.items() if code.isdigit() and int(code) >= 500)
    return dict(out)


def locust_totals(prefix: Path) -> str:
    """Locust's own aggregated figures (its CSV), as a cross-check of the ledger's."""
    path = prefix.with_name(prefix.name + "_stats.csv")
    try:
        with open(path, newline="") as f:
            for row in csv.DictReader(f):
                if row.get("Name") == "Aggregated":
                    return (f"{int(row['Request Count']):,} requests, {int(row['Failure Count']):,} failures, "
                            f"{float(row['Requests/s']):.1f} req/s, p50 {row['50%']} ms, p99 {row['99%']} ms")
    except (OSError, KeyError, ValueError):
        pass
    return "no Locust CSV"


def run_backend(backend: str, url: str, database: str, args: argparse.Namespace) -> dict[str, Any]:
    """Migrate, serve, load, verify; the result of one backend."""
    tmp = Path(tempfile.mkdtemp(prefix=f"resonance-load-{backend}-"))
    ledger_dir = tmp / "ledger"
    ledger_dir.mkdir()
    if backend == "sqlite" and not url:
        url = f"sqlite:///{tmp}/resonance.db"
    service = Service(url, args.workers, tmp, args.log_level)
    print(f"== {backend}: {database}; migrating and seeding", flush=True)
    service.prepare()
    try:
        with service:
            print(f"== {backend}: service on {service.base} ({args.workers} workers); Locust: {args.users} users, "
                  f"{args.seconds} s, {args.assets} assets", flush=True)
            prefix = tmp / "locust"
            cmd = [PY, "-m", "locust", "-f", str(LOCUSTFILE), "--headless", "-u", str(args.users),
                   "-r", str(args.spawn_rate), "-t", f"{args.seconds}s", "--host", service.base,
                   "--stop-timeout", "30", "--assets", str(args.assets), "--ledger-dir", str(ledger_dir),
                   "--csv", str(prefix), "--only-summary", "--loglevel", "WARNING"]
            env = {k: v for k, v in os.environ.items() if k != "RESONANCE_API_KEY"}
            server_cpu0, locust_cpu0 = cpu_seconds(service.proc.pid), _children_cpu()
            with open(tmp / "locust.log", "wb") as log:
                done = subprocess.run(cmd, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT,
                                      timeout=args.seconds + 900, check=False)
            server_cpu, locust_cpu = cpu_seconds(service.proc.pid) - server_cpu0, _children_cpu() - locust_cpu0
            ledger = read_ledger(ledger_dir)
            server_errors, ws_sessions_5xx = server_five_xx(service.base)
            stored = stored_measurements(service.base, [a["id"] for a in ledger["assets"]])
    except Exception:
        print(f"   (server log: {service.log_path}; Locust log: {tmp / 'locust.log'})", file=sys.stderr)
        raise
    window = max(1e-9, ledger["stopping"] - ledger["started"])
    drain = max(0.0, ledger["stopped"] - ledger["stopping"])
    rec = reconcile([as_reading(r) for r in ledger["acknowledged"]], stored,
                    [as_reading(r) for r in ledger["unanswered"]], run_prefix=ledger["run"] + "-")
    five_xx = five_xx_by_route(ledger["status"])
    routes = route_rows(ledger["times"], ledger["failures"], five_xx, window, ledger["in_window"])
    by_transport = Counter(row[5] for row in ledger["acknowledged"])
    rs = rec.summary()
    clients_5xx = sum(five_xx.values())
    checks = {
        "no 5xx answer (clients)": clients_5xx == 0,
        "no 5xx answer (server metrics, HTTP routes)": server_errors == 0,
        "no acknowledged measurement lost": rs["lost"] == 0,
        "no measurement stored twice": rs["doubled"] == 0,
        "no acknowledged measurement changed": rs["changed"] == 0,
        "nothing stored that was not sent": rs["unexpected"] == 0,
        "batches sent again answered as duplicates only": ledger["resent_applied"] == 0,
        "no reading refused": not ledger["refused"],
        "some measurements acknowledged": rs["acknowledged"] > 0,
    }
    result = {
        "backend": backend, "backend_title": {"sqlite": "SQLite", "postgres": "PostgreSQL"}[backend],
        "database": database, "users": args.users, "spawn_rate": args.spawn_rate, "seconds": args.seconds,
        "assets": args.assets, "workers": args.workers, "window_s": window, "drain_s": drain,
        "setup_s": ledger.get("setup_s") or 0.0,
        "run": ledger["run"], "routes": routes, "reconciliation": rs, "by_transport": dict(by_transport),
        "resent": ledger["resent"], "resent_applied": ledger["resent_applied"],
        "refused": len(ledger["refused"]), "refused_sample": ledger["refused"][:5],
        "five_xx": clients_5xx, "server_five_xx": server_errors,
        "server_ws_sessions_5xx": ws_sessions_5xx, "checks": checks, "ok": all(checks.values()),
        "server_cpu_s": server_cpu, "locust_cpu_s": locust_cpu,
        "locust_exit": done.returncode, "locust_totals": locust_totals(prefix),
        "lost_sample": [r._asdict() for r in rec.lost[:5]], "doubled_sample": rec.doubled[:5],
        "unexpected_sample": [r._asdict() for r in rec.unexpected[:5]],
        "server_problems": server_problems(service.log_path),
        "folder": str(tmp),
    }
    if not args.keep and result["ok"]:
        shutil.rmtree(tmp, ignore_errors=True)
        result["folder"] = ""
    return result


def print_result(result: dict[str, Any]) -> None:
    rs = result["reconciliation"]
    print(f"\n== {result['backend_title']}: {result['database']}")
    print(f"window {result['window_s']:.1f} s to the time limit, then {result['drain_s']:.1f} s for the users' last "
          f"tasks (setup of the assets before it: {result['setup_s']:.1f} s)")
    print(route_table(result["routes"]))
    print(f"Locust's own totals: {result['locust_totals']} (exit status {result['locust_exit']})")
    print(f"CPU seconds: service {result['server_cpu_s']:.0f} (all workers), Locust {result['locust_cpu_s']:.0f} "
          f"(setup included), over a {result['window_s']:.0f} s window on {os.cpu_count()} cores")
    print(f"measurements acknowledged {rs['acknowledged']:,} ({rs['acknowledged'] / result['window_s']:.0f}/s; "
          + ", ".join(f"{k} {v:,}" for k, v in sorted(result["by_transport"].items()))
          + f"); batches sent again {result['resent']:,}, applied again {result['resent_applied']}")
    print(f"5xx: clients {result['five_xx']}, server {result['server_five_xx']} (HTTP routes; WebSocket sessions "
          f"under a 5xx label {result['server_ws_sessions_5xx']}); read back: stored {rs['stored']:,}, "
          f"lost {rs['lost']}, doubled {rs['doubled']}, changed {rs['changed']}, unexpected {rs['unexpected']}, "
          f"unanswered {rs['unanswered']} (stored {rs['unanswered_stored']}), refused {result['refused']}")
    for name, good in result["checks"].items():
        print(f"  [{'ok' if good else 'FAILED'}] {name}")
    for problem in result["server_problems"]:
        print(f"  service log: {problem}")
    for key in ("refused_sample", "lost_sample", "doubled_sample", "unexpected_sample"):
        if result[key]:
            print(f"  {key.replace('_', ' ')}: {result[key]}")
    if result["folder"]:
        print(f"  logs and ledgers kept in {result['folder']}")


def machine() -> str:
    from bench.common import machine_info

    info = machine_info()
    return (f"{info['nproc']} cores shared with other work ({info['cpu']}, {info['memory']} RAM, load average "
            f"at start {info['load_at_start']}), Python {info['python']}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m bench.load.run", formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="The Locust load test (make load): the service as make run starts it, on SQLite and, "
                    "when available, PostgreSQL; per-route requests/s, p50 and p99; checks of no 5xx and "
                    "of no lost or doubled measurement.")
    ap.add_argument("--users", type=int, default=FULL["users"], help="concurrent Locust users")
    ap.add_argument("--spawn-rate", type=float, default=10, help="users started per second")
    ap.add_argument("--seconds", type=int, default=FULL["seconds"], help="run time of each backend")
    ap.add_argument("--assets", type=int, default=FULL["assets"], help="assets load-000, … (at least --users)")
    ap.add_argument("--workers", type=int, default=default_workers(),
                    help="worker processes of the service (make run's default: one per core, at most 4)")
    ap.add_argument("--backend", choices=("all", "sqlite", "postgres"), default="all",
                    help="all: SQLite, then PostgreSQL when available (else skipped)")
    ap.add_argument("--postgres-url", default=os.environ.get("RESONANCE_LOAD_POSTGRES_URL", ""),
                    help="a PostgreSQL database to migrate and use (env RESONANCE_LOAD_POSTGRES_URL; "
                         "unset: a throw-away cluster when PostgreSQL is installed)")
    ap.add_argument("--log-level", default=os.environ.get("LOG_LEVEL", "INFO"), help="the service's log level")
    ap.add_argument("--doc", type=Path, default=None,
                    help=f"write the figures into this file's '## Load test (Locust)' section "
                         f"(unset: {DOC.relative_to(REPO)} at the full setting "
                         f"{FULL['users']} users, {FULL['seconds']} s, {FULL['assets']} assets, else none)")
    ap.add_argument("--no-doc", action="store_true", help="write no Markdown")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folders (logs, ledgers)")
    args = ap.parse_args(argv)
    if args.users < 1 or args.seconds < 1 or args.assets < args.users:
        ap.error("need users ≥ 1, seconds ≥ 1 and assets ≥ users (each user owns at least one asset)")
    try:
        import locust  # noqa: F401
        import websocket  # noqa: F401
    except ImportError as exc:
        print(f"{exc.name} is missing: install the load extra (pip install -e '.[load]', or make load)",
              file=sys.stderr)
        return 2

    started = dt.datetime.now(dt.UTC)
    host = machine()
    results, skipped, failed_to_run = [], [], []

    def attempt(backend: str, url: str, label: str) -> None:
        try:
            results.append(run_backend(backend, url, label, args))
        except Exception as exc:  # noqa: BLE001 - reported, and the run fails
            note = f"{backend}: the run could not be completed: {exc}"
            print(f"\n== {note}", file=sys.stderr)
            failed_to_run.append(note)
            return
        print_result(results[-1])
    if args.backend in ("all", "sqlite"):
        attempt("sqlite", "", "SQLite (WAL, `synchronous=FULL`), a fresh file in a temporary folder")
    if args.backend in ("all", "postgres"):
        pg = None
        if args.postgres_url:
            url, why, label = args.postgres_url, "", "PostgreSQL at `RESONANCE_LOAD_POSTGRES_URL`"
        else:
            pg = ThrowawayPostgres()
            why = pg.start()
            url = pg.url
            label = (f"PostgreSQL {pg.version}, a throw-away cluster in a temporary folder on 127.0.0.1 "
                     "(default settings, fsync on)")
        try:
            if why:
                note = f"PostgreSQL: skipped ({why}; set RESONANCE_LOAD_POSTGRES_URL to use a server)."
                print(f"\n== {note}")
                (failed_to_run if args.backend == "postgres" else skipped).append(note)
            else:
                attempt("postgres", url, label)
        finally:
            if pg is not None:
                pg.stop()

    command = "python -m bench.load.run" + "".join(
        " " + shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    meta = {"command": command, "date": started.strftime("%Y-%m-%d %H:%M"), "machine": host}
    OUT.mkdir(parents=True, exist_ok=True)
    for r in results:
        (OUT / f"{r['backend']}.json").write_text(json.dumps({**r, "meta": meta}, indent=1, default=str))
    full = all(getattr(args, k) == v for k, v in FULL.items())
    doc = None if args.no_doc else (args.doc or (DOC if full else None))
    if doc is not None and results:
        section = render_section(results, meta, skipped + failed_to_run)
        doc.write_text(replace_section(doc.read_text() if doc.exists() else "", section))
        print(f"\nwrote the '## Load test (Locust)' section of {doc}")
    elif not full and not args.no_doc:
        print(f"\n(a shorter run than {FULL['users']} users, {FULL['seconds']} s, {FULL['assets']} assets: "
              f"no Markdown written; --doc {DOC.relative_to(REPO)} writes it)")
    ok = bool(results) and all(r["ok"] for r in results) and not failed_to_run
    print("\n== load test: " + ("all checks passed" if ok else "FAILED"))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
