"""Locust users of Resonance: mixed ingest (JSON batch, NDJSON, WebSocket) and reads.

Run headless against a server on loopback, bounded in time, e.g.::

    locust -f bench/load/locustfile.py --headless -u 50 -r 10 -t 60s --host http://127.0.0.1:8000 \\
           --assets 200 --ledger-dir /tmp/ledger

(``python -m bench.load.run``, ``make load``, does this and checks the outcome.) Before the test
the assets ``load-000``, … are created from the steam-turbine example, or reused when they exist
(their readings then go on after the last stored cycles). User ``n`` of ``U`` owns the assets whose
index is ``n`` modulo ``U``, so its readings rise in cycles per component; every reading carries a
client id, and a request that failed without an answer (or with a 5xx) is sent again with the same
ids. Reads go to any asset. Requests are named by route template; each WebSocket round trip is a
request of type ``WS``. At the end every process writes a ledger (``ledger-<pid>.json`` in
``--ledger-dir``): the readings acknowledged, refused and left unanswered, and every request's
time and status, which the driver reconciles with what the server stores. One Locust process
(not ``--processes``): the users are numbered within it.
"""

from __future__ import annotations

import itertools
import json
import os
import random
import secrets
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import gevent
import requests
import websocket  # websocket-client: plain sockets, cooperative under Locust's gevent
from locust import FastHttpUser, between, events, task
from locust.runners import MasterRunner

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from bench.load import plan

NDJSON = "application/x-ndjson"
MEASUREMENTS = "/v1/assets/{asset_id}/measurements"
STREAM = "/v1/assets/{asset_id}/stream"
NAME_BATCH = f"{MEASUREMENTS} (JSON batch)"
NAME_RESENT = f"{MEASUREMENTS} (JSON batch, sent again)"
NAME_NDJSON = f"{MEASUREMENTS} (NDJSON)"
NAME_WS = f"{STREAM} (message)"
NAME_WS_OPEN = f"{STREAM} (connect)"
ATTEMPTS = 4
TIMEOUT_S = 60.0


class Asset:
    """An asset under test and, for its owner, the index of each component's next reading."""

    def __init__(self, index: int, asset_id: str, next_k: dict[str, int]) -> None:
        self.index, self.id, self.name = index, asset_id, plan.asset_name(index)
        self.next_k = next_k
        self.last_batch: list[dict[str, Any]] | None = None

    def take(self, n: int, how: str) -> list[dict[str, Any]]:
        """The next ``n`` readings (fewer near the end of the path), spread over the components,
        to be sent ``how`` (json, ndjson or ws): in flight until answered."""
        out = []
        components = [cid for cid, _ in plan.COMPONENTS]
        for _ in range(n):
            live = [c for c in components if self.next_k[c] >= 0]
            if not live:
                break
            cid = random.choice(live)
            m = plan.reading(self.name, cid, self.next_k[cid], RUN)
            if m is None:
                self.next_k[cid] = -1
                continue
            self.next_k[cid] += 1
            out.append(m)
            IN_FLIGHT[(self.id, m["id"])] = _row(self, m, how)
        return out


RUN = f"L{time.strftime('%Y%m%d%H%M%S', time.gmtime())}{secrets.token_hex(3)}"
ASSETS: list[Asset] = []
USER_NUMBERS = itertools.count()
LEDGER: dict[str, Any] = {
    "run": RUN, "pid": os.getpid(), "started": None, "stopping": None, "stopped": None,
    "assets": [], "acknowledged": [], "refused": [], "unanswered": [],
    "resent": 0, "resent_applied": 0,
}
#: Readings taken for sending and not yet answered: at the end, the ones left unanswered.
IN_FLIGHT: dict[tuple[str, str], list[Any]] = {}
TIMES: dict[str, list[float]] = defaultdict(list)
FAILURES: Counter[str] = Counter()
#: Requests that ended before the time limit (the rate's numerator).
IN_WINDOW: Counter[str] = Counter()
STATUS: dict[str, Counter[str]] = defaultdict(Counter)


def _headers() -> dict[str, str]:
    key = os.environ.get("RESONANCE_API_KEY")
    return {"Authorization": f"Bearer {key}"} if key else {}


def _row(asset: Asset, m: dict[str, Any], how: str = "") -> list[Any]:
    return [asset.id, m["id"], m["component"], m["cycles"], m["value"], how]


def _settle(asset: Asset, items: list[dict[str, Any]], outcome: str, how: str) -> None:
    """Readings answered: ``outcome`` is ``acknowledged`` or ``refused``."""
    for m in items:
        IN_FLIGHT.pop((asset.id, m["id"]), None)
        LEDGER[outcome].append(_row(asset, m, how))


# --- setup ----------------------------------------------------------------------------------

@events.init_command_line_parser.add_listener
def _arguments(parser) -> None:
    parser.add_argument("--assets", type=int, default=200, env_var="RESONANCE_LOAD_ASSETS",
                        help="assets load-000, … to create or reuse (default 200)")
    parser.add_argument("--ledger-dir", default="", env_var="RESONANCE_LOAD_LEDGER_DIR",
                        help="folder for ledger-<pid>.json (default: none written)")


def _get(session: requests.Session, base: str, path: str, **params: Any) -> Any:
    r = session.get(base + path, params=params, timeout=TIMEOUT_S)
    r.raise_for_status()
    return r.json()


def _pages(session: requests.Session, base: str, path: str, **params: Any):
    offset = 0
    while True:
        page = _get(session, base, path, limit=1000, offset=offset, **params)
        yield from page["items"]
        offset += len(page["items"])
        if not page["items"] or offset >= page["total"]:
            return


def _last_cycles(session: requests.Session, base: str, asset_id: str, component: str) -> float | None:
    path = f"/v1/assets/{asset_id}/measurements"
    total = _get(session, base, path, component=component, limit=1)["total"]
    if not total:
        return None
    return float(_get(session, base, path, component=component, limit=1, offset=total - 1)["items"][0]["cycles"])


def setup_assets(base: str, count: int) -> list[Asset]:
    """Create the assets ``load-000``, … that are missing and read where the others' readings stand."""
    with requests.Session() as s:
        s.headers.update(_headers())
        definition = plan.system_definition()
        system = next((x for x in _pages(s, base, "/v1/systems") if x["name"] == definition["name"]), None)
        if system is None:
            r = s.post(base + "/v1/systems", json=definition, timeout=TIMEOUT_S)
            r.raise_for_status()
            system = r.json()
        existing = {a["name"]: a for a in _pages(s, base, "/v1/assets")}
        wanted = [cid for cid, _ in plan.COMPONENTS]
        out = []
        for i in range(count):
            found = existing.get(plan.asset_name(i))
            if found is None:
                r = s.post(base + "/v1/assets", json=plan.asset_body(i, system["id"]), timeout=TIMEOUT_S)
                r.raise_for_status()
                out.append(Asset(i, r.json()["id"], {c: 0 for c in wanted}))
                continue
            have = [c["id"] for c in found["components"]]
            if have != wanted:
                raise RuntimeError(f"asset {found['name']} has components {have}, not {wanted}")
            out.append(Asset(i, found["id"], {c: plan.next_index(_last_cycles(s, base, found["id"], c))
                                              for c in wanted}))
        return out


@events.init.add_listener
def _init(environment, **_kw) -> None:
    if isinstance(environment.runner, MasterRunner) or not environment.host:
        return
    _ensure_assets(environment)


def _ensure_assets(environment) -> None:
    if ASSETS:
        return
    count = environment.parsed_options.assets if environment.parsed_options else 200
    t0 = time.perf_counter()
    ASSETS.extend(setup_assets(environment.host.rstrip("/"), count))
    LEDGER["assets"] = [{"index": a.index, "id": a.id, "name": a.name, "next": dict(a.next_k)} for a in ASSETS]
    LEDGER["setup_s"] = time.perf_counter() - t0


@events.test_start.add_listener
def _started(environment, **_kw) -> None:
    if not isinstance(environment.runner, MasterRunner):
        _ensure_assets(environment)
    LEDGER["started"] = time.time()


@events.test_stopping.add_listener
def _stopping(**_kw) -> None:
    # From here on no user takes new readings: one woken from its wait just as it is told to
    # stop may still start a task before the stop reaches it, and would leave them unsent.
    LEDGER["stopping"] = time.time()


@events.request.add_listener
def _timed(request_type, name, response_time, exception=None, **_kw) -> None:
    key = f"{request_type} {name}"
    TIMES[key].append(float(response_time))
    if LEDGER["stopping"] is None:
        IN_WINDOW[key] += 1
    if exception is not None:
        FAILURES[key] += 1


@events.test_stop.add_listener
def _stopped(environment, **_kw) -> None:
    LEDGER["stopped"] = time.time()
    LEDGER["unanswered"] = list(IN_FLIGHT.values())
    folder = environment.parsed_options.ledger_dir if environment.parsed_options else ""
    if not folder or isinstance(environment.runner, MasterRunner):
        return
    body = {**LEDGER, "times": TIMES, "failures": FAILURES, "status": STATUS, "in_window": IN_WINDOW,
            "users": environment.runner.target_user_count if environment.runner else None}
    path = Path(folder) / f"ledger-{os.getpid()}.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(body))
    tmp.replace(path)


# --- users ----------------------------------------------------------------------------------

def _why(r: Any) -> str:
    """A short reason for a failed request: the answer's start, or the transport error."""
    return (getattr(r, "text", None) or str(getattr(r, "error", None) or ""))[:300]


def _header(r: Any, name: str) -> str | None:
    try:
        return r.headers.get(name) if r.headers is not None else None
    except Exception:  # noqa: BLE001 - an error response has no usable headers
        return None


def _problem_status(body: Any) -> int | None:
    """The status of a problem document answered for one line or message (None for an estimate)."""
    if isinstance(body, dict) and "applied" not in body:
        return int(body.get("status") or 0)
    return None


class ResonanceUser(FastHttpUser):
    """Owns some assets and ingests into them; reads any asset."""

    wait_time = between(*plan.WAIT_S)
    connection_timeout = TIMEOUT_S
    network_timeout = TIMEOUT_S

    def on_start(self) -> None:
        self.number = next(USER_NUMBERS)
        users = max(1, self.environment.runner.target_user_count or 1)
        self.owned = [a for a in ASSETS if a.index % users == self.number]
        self.headers = _headers()

    # helpers

    def _own(self) -> Asset | None:
        """One of the user's assets to ingest into; None once the test is stopping."""
        if not self.owned or LEDGER["stopping"] is not None:
            return None
        return random.choice(self.owned)

    def _status(self, key: str, code: int | str) -> None:
        STATUS[key][str(code)] += 1

    def _backoff(self, attempt: int, retry_after: str | None = None) -> None:
        try:
            wait = float(retry_after) if retry_after else 0.0
        except ValueError:
            wait = 0.0
        gevent.sleep(min(5.0, max(wait, 0.25 * 2 ** attempt)))

    # ingest

    def _post_batch(self, asset: Asset, items: list[dict[str, Any]], name: str) -> None:
        """A JSON batch, sent again with the same ids after a 5xx or no answer."""
        key = f"POST {name}"
        for attempt in range(ATTEMPTS):
            with self.client.post(MEASUREMENTS.format(asset_id=asset.id), json={"measurements": items},
                                  headers=self.headers, name=name, catch_response=True) as r:
                code = r.status_code or 0
                self._status(key, code)
                if code == 200:
                    try:
                        body = r.json()
                    except ValueError:
                        body = {"applied": -1, "duplicates": 0}
                    if body["applied"] + body["duplicates"] != len(items):
                        r.failure(f"{body['applied']} applied + {body['duplicates']} duplicates of {len(items)}")
                        return
                    if name == NAME_RESENT:
                        LEDGER["resent"] += 1
                        LEDGER["resent_applied"] += body["applied"]
                        if body["applied"]:
                            r.failure(f"{body['applied']} of a batch sent again were applied again")
                        return
                    _settle(asset, items, "acknowledged", "json")
                    asset.last_batch = items
                    return
                if code and code < 500:
                    r.failure(f"{code}: {r.text[:300]}")
                    if name != NAME_RESENT:
                        _settle(asset, items, "refused", str(code))
                    return
                r.failure(f"{code or 'no answer'}: {_why(r)}")
                retry_after = _header(r, "retry-after")
            self._backoff(attempt, retry_after)

    @task(3)
    def ingest_batch(self) -> None:
        asset = self._own()
        items = asset.take(random.randint(*plan.BATCH_READINGS), "json") if asset else []
        if items:
            self._post_batch(asset, items, NAME_BATCH)

    @task(1)
    def ingest_batch_again(self) -> None:
        """The last acknowledged batch once more, with its ids: every reading a duplicate."""
        done = [a for a in self.owned if a.last_batch and LEDGER["stopping"] is None]
        if done:
            asset = random.choice(done)
            self._post_batch(asset, asset.last_batch, NAME_RESENT)

    def _answered(self, asset: Asset, items: list[dict[str, Any]], answers: list[Any], how: str,
                  key: str) -> list[dict[str, Any]]:
        """Record the per-reading answers; returns the readings to send again (5xx or no answer)."""
        again = []
        for i, m in enumerate(items):
            if i >= len(answers):
                again.append(m)
                continue
            status = _problem_status(answers[i])
            if status is None:
                _settle(asset, [m], "acknowledged", how)
            elif status >= 500:
                self._status(key + " [line]", status)
                again.append(m)
            else:
                self._status(key + " [line]", status)
                _settle(asset, [m], "refused", str(status))
        return again

    @task(2)
    def ingest_ndjson(self) -> None:
        asset = self._own()
        items = asset.take(random.randint(*plan.NDJSON_LINES), "ndjson") if asset else []
        key = f"POST {NAME_NDJSON}"
        for attempt in range(ATTEMPTS):
            if not items:
                return
            body = "".join(json.dumps(m) + "\n" for m in items).encode()
            with self.client.post(MEASUREMENTS.format(asset_id=asset.id), data=body, name=NAME_NDJSON,
                                  headers={**self.headers, "Content-Type": NDJSON}, catch_response=True) as r:
                code = r.status_code or 0
                self._status(key, code)
                if code and code < 500 and code != 200:
                    r.failure(f"{code}: {r.text[:300]}")
                    _settle(asset, items, "refused", str(code))
                    return
                answers = []
                if code == 200:
                    try:
                        answers = [json.loads(line) for line in r.text.splitlines() if line.strip()]
                    except ValueError:
                        answers = []
                again = self._answered(asset, items, answers, "ndjson", key)
                if again:
                    r.failure(f"{len(again)} of {len(items)} lines without an estimate (status {code or 'none'})")
                items = again
            if items:
                self._backoff(attempt)

    def _ws_url(self, asset: Asset) -> str:
        base = self.host.rstrip("/")
        scheme = "wss" if base.startswith("https") else "ws"
        return scheme + base[base.index(":"):] + STREAM.format(asset_id=asset.id)

    def _fire(self, name: str, started: float, length: int, exception: Exception | None) -> None:
        self.environment.events.request.fire(
            request_type="WS", name=name, response_time=(time.perf_counter() - started) * 1000.0,
            response_length=length, exception=exception, context={})

    @task(2)
    def ingest_websocket(self) -> None:
        """One connection, then one message per reading, each round trip timed."""
        asset = self._own()
        items = asset.take(random.randint(*plan.WS_MESSAGES), "ws") if asset else []
        key = f"WS {NAME_WS}"
        for attempt in range(ATTEMPTS):
            if not items:
                return
            t0 = time.perf_counter()
            try:
                ws = websocket.create_connection(self._ws_url(asset), timeout=TIMEOUT_S,
                                                 header=[f"{k}: {v}" for k, v in self.headers.items()])
            except Exception as exc:  # noqa: BLE001 - any failure to connect is reported and retried
                self._fire(NAME_WS_OPEN, t0, 0, exc)
                self._status(f"WS {NAME_WS_OPEN}", getattr(exc, "status_code", 0) or 0)
                self._backoff(attempt)
                continue
            self._fire(NAME_WS_OPEN, t0, 0, None)
            self._status(f"WS {NAME_WS_OPEN}", 101)
            answers: list[Any] = []
            try:
                for m in items:
                    t0 = time.perf_counter()
                    try:
                        ws.send(json.dumps(m))
                        raw = ws.recv()
                        answer = json.loads(raw)
                    except Exception as exc:  # noqa: BLE001 - the socket broke: the rest is sent again
                        self._fire(NAME_WS, t0, 0, exc)
                        self._status(key, 0)
                        break
                    status = _problem_status(answer)
                    self._status(key, 200 if status is None else status)
                    self._fire(NAME_WS, t0, len(raw), None if status is None else
                               RuntimeError(f"{status}: {answer.get('detail', '')[:300]}"))
                    answers.append(answer)
            finally:
                try:
                    ws.close()
                except Exception:  # noqa: BLE001 - closing a broken socket
                    pass
            items = self._answered(asset, items, answers, "ws", key)
            if items:
                self._backoff(attempt)

    # reads

    def _read(self, path: str, name: str, query: str = "") -> None:
        asset = random.choice(ASSETS)
        with self.client.get(path.format(asset_id=asset.id) + query, headers=self.headers,
                             name=name, catch_response=True) as r:
            code = r.status_code or 0
            self._status(f"GET {name}", code)
            if code != 200:
                r.failure(f"{code or 'no answer'}: {_why(r)}")

    @task(3)
    def read_state(self) -> None:
        self._read("/v1/assets/{asset_id}/state", "/v1/assets/{asset_id}/state")

    @task(2)
    def read_rul(self) -> None:
        self._read("/v1/assets/{asset_id}/rul", "/v1/assets/{asset_id}/rul")

    @task(1)
    def read_history(self) -> None:
        component = random.choice(plan.COMPONENTS)[0]
        self._read("/v1/assets/{asset_id}/history", "/v1/assets/{asset_id}/history", f"?component={component}")
