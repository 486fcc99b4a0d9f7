"""Pure pieces of the load test: percentiles, per-route figures, the reconciliation of
acknowledged and stored measurements, and the Markdown section of docs/benchmarks.md.

Nothing here talks to a server or imports Locust, so the unit tests run them directly.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

SECTION_HEADING = "## Load test (Locust)"
BEFORE_HEADING = "## Regression guard"


class Reading(NamedTuple):
    """One measurement as the load test sent it or read it back."""

    asset: str
    id: str | None
    component: str
    cycles: float
    value: float

    @property
    def key(self) -> tuple[str, str | None]:
        return self.asset, self.id


def as_reading(row: Sequence[Any] | Mapping[str, Any]) -> Reading:
    """A Reading from a ledger row ``[asset, id, component, cycles, value]`` or a mapping."""
    if isinstance(row, Mapping):
        return Reading(str(row["asset"]), row.get("id"), str(row["component"]), float(row["cycles"]),
                       float(row["value"]))
    asset, mid, component, cycles, value = row[:5]
    return Reading(str(asset), mid, str(component), float(cycles), float(value))


@dataclass
class Reconciliation:
    """What the stored measurements say about the acknowledged ones.

    * ``lost``: acknowledged, not stored;
    * ``changed``: acknowledged, stored under the same id with other content (acknowledged, stored);
    * ``doubled``: stored more than once, under one client id or at one cycle count of a component;
    * ``unexpected``: stored with an id of this run, though never sent or refused;
    * ``unanswered_stored``: sent without an answer (a request cut short) and stored once, which is
      allowed: the client cannot know.
    """

    acknowledged: int = 0
    stored: int = 0
    lost: list[Reading] = field(default_factory=list)
    changed: list[tuple[Reading, Reading]] = field(default_factory=list)
    doubled: list[tuple[str, str, str, int]] = field(default_factory=list)
    unexpected: list[Reading] = field(default_factory=list)
    unanswered: int = 0
    unanswered_stored: int = 0

    @property
    def ok(self) -> bool:
        return not (self.lost or self.changed or self.doubled or self.unexpected)

    def summary(self) -> dict[str, int]:
        return {"acknowledged": self.acknowledged, "stored": self.stored, "lost": len(self.lost),
                "changed": len(self.changed), "doubled": len(self.doubled),
                "unexpected": len(self.unexpected), "unanswered": self.unanswered,
                "unanswered_stored": self.unanswered_stored}


def reconcile(acknowledged: Iterable[Reading], stored: Iterable[Reading],
              unanswered: Iterable[Reading] = (), run_prefix: str = "") -> Reconciliation:
    """Compare what the server acknowledged with what it stores.

    ``stored`` is every stored measurement of the assets under test (earlier runs' too: they count
    for doubling); ``run_prefix`` starts every client id this run used, so stored measurements of
    this run that were never acknowledged nor left unanswered are found. An acknowledgement that
    appears twice in ``acknowledged`` (a batch sent again and answered as duplicates) counts once.
    """
    stored = list(stored)
    acked = {r.key: r for r in acknowledged}
    pending = {r.key for r in unanswered} - set(acked)
    out = Reconciliation(acknowledged=len(acked), unanswered=len(pending))

    by_id = Counter(r.key for r in stored if r.id is not None)
    by_cycles = Counter((r.asset, r.component, r.cycles) for r in stored)
    out.doubled += [("id", asset, str(mid), n) for (asset, mid), n in sorted(by_id.items()) if n > 1]
    out.doubled += [("cycles", asset, f"{component}@{cycles:g}", n)
                    for (asset, component, cycles), n in sorted(by_cycles.items()) if n > 1]

    first: dict[tuple[str, str | None], Reading] = {}
    for r in stored:
        if r.id is not None:
            first.setdefault(r.key, r)
    for key, sent in acked.items():
        got = first.get(key)
        if got is None:
            out.lost.append(sent)
        elif (got.component, got.cycles, got.value) != (sent.component, sent.cycles, sent.value):
            out.changed.append((sent, got))
    for key, got in first.items():
        if not (run_prefix and got.id and got.id.startswith(run_prefix)):
            continue
        out.stored += 1
        if key in pending:
            out.unanswered_stored += 1
        elif key not in acked:
            out.unexpected.append(got)
    return out


def percentile(values: Sequence[float], q: float) -> float:
    """The ``q`` quantile (0 ≤ q ≤ 1) with linear interpolation between ranks (numpy's default)."""
    if not values:
        return math.nan
    if not 0.0 <= q <= 1.0:
        raise ValueError(f"q must be in [0, 1], got {q!r}")
    xs = sorted(values)
    pos = q * (len(xs) - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


#: The order of the routes in the tables (ingest first, then reads); others follow by name.
ROUTE_ORDER = (
    "POST /v1/assets/{asset_id}/measurements (JSON batch)",
    "POST /v1/assets/{asset_id}/measurements (JSON batch, sent again)",
    "POST /v1/assets/{asset_id}/measurements (NDJSON)",
    "WS /v1/assets/{asset_id}/stream (message)",
    "WS /v1/assets/{asset_id}/stream (connect)",
    "GET /v1/assets/{asset_id}/state",
    "GET /v1/assets/{asset_id}/rul",
    "GET /v1/assets/{asset_id}/history",
)


def route_rows(times: Mapping[str, Sequence[float]], failures: Mapping[str, int],
               five_xx: Mapping[str, int], seconds: float,
               in_window: Mapping[str, int] | None = None) -> list[dict[str, Any]]:
    """Per route (``"TYPE name"``): requests, requests/s over ``seconds``, p50 and p99 in ms,
    failures and 5xx answers; then an ``All`` row.

    The rate counts ``in_window[route]`` requests (those that ended within the ``seconds``)
    when given, else every request timed.
    """
    order = {name: i for i, name in enumerate(ROUTE_ORDER)}
    names = sorted(set(times) | set(failures) | set(five_xx), key=lambda n: (order.get(n, len(order)), n))
    rows, every, counted = [], [], 0

    def rate(n: int) -> float:
        return n / seconds if seconds > 0 else math.nan

    for name in names:
        ts = list(times.get(name, ()))
        every += ts
        n = len(ts) if in_window is None else int(in_window.get(name, 0))
        counted += n
        rows.append({"route": name, "requests": len(ts), "rps": rate(n),
                     "p50_ms": percentile(ts, 0.5), "p99_ms": percentile(ts, 0.99),
                     "failures": int(failures.get(name, 0)), "5xx": int(five_xx.get(name, 0))})
    rows.append({"route": "All", "requests": len(every), "rps": rate(counted),
                 "p50_ms": percentile(every, 0.5), "p99_ms": percentile(every, 0.99),
                 "failures": sum(int(v) for v in failures.values()),
                 "5xx": sum(int(v) for v in five_xx.values())})
    return rows


def fmt_ms(x: float) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{x:.0f}" if x >= 100 else f"{x:.1f}" if x >= 10 else f"{x:.2f}"


def route_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The per-route Markdown table."""
    lines = ["| route | requests | req/s | p50 ms | p99 ms | failures | 5xx |", "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        name = "**all**" if r["route"] == "All" else f"`{r['route']}`"
        lines.append(f"| {name} | {r['requests']:,} | {r['rps']:.1f} | {fmt_ms(r['p50_ms'])} | "
                     f"{fmt_ms(r['p99_ms'])} | {r['failures']:,} | {r['5xx']:,} |")
    return "\n".join(lines)


def render_run(run: Mapping[str, Any]) -> str:
    """One backend's subsection: the setting, the per-route table and the checks."""
    rec = run["reconciliation"]
    checks = run["checks"]
    verdict = "passed" if run["ok"] else "**FAILED**: " + "; ".join(c for c, good in checks.items() if not good)
    lines = [
        f"### {run['backend_title']}",
        "",
        f"{run['users']} users (spawned {run['spawn_rate']}/s), {run['seconds']} s, {run['assets']} assets, "
        f"`python -m app.serve --workers {run['workers']}` as `make run` starts it; {run['database']}. "
        f"Requests/s count the requests that ended within the {run['window_s']:.1f} s from the start to "
        f"the time limit (the spawn ramp included); the users then finished their tasks in "
        f"{run['drain_s']:.1f} s more, and every request is in the percentiles.",
        "",
        route_table(run["routes"]),
        "",
        f"* Measurements acknowledged: **{rec['acknowledged']:,}** "
        f"({rec['acknowledged'] / run['window_s']:.0f} per second; "
        f"by JSON batch {run['by_transport'].get('json', 0):,}, "
        f"NDJSON {run['by_transport'].get('ndjson', 0):,}, WebSocket {run['by_transport'].get('ws', 0):,}); "
        f"{run['resent']:,} batches sent again with their ids, all answered as duplicates"
        + ("" if run["resent_applied"] == 0 else f" except {run['resent_applied']:,} measurements applied again") + ".",
        f"* CPU seconds: the service {run['server_cpu_s']:.0f} (all workers; "
        f"{rec['acknowledged'] / max(run['server_cpu_s'], 1e-9):.0f} measurements per CPU-second, the reads included), "
        f"Locust {run['locust_cpu_s']:.0f}, from Locust's start (the setup of the assets) to its end.",
        f"* 5xx answers: **{run['five_xx']}** seen by the clients, {run['server_five_xx']} counted by the "
        f"server on its HTTP routes (`resonance_http_requests_total`).",
        f"* Read back over the API: {rec['stored']:,} stored with this run's ids; lost **{rec['lost']}**, "
        f"doubled **{rec['doubled']}**, changed {rec['changed']}, stored though refused or never sent "
        f"{rec['unexpected']}; readings whose request got no answer after its retries {rec['unanswered']} "
        f"(of them stored {rec['unanswered_stored']}, which the client cannot know). Readings refused: "
        f"{run['refused']}.",
        f"* Checks: {verdict}.",
    ]
    if not run["ok"] and run.get("server_problems"):
        lines.append("* The service logged: " + "; ".join(f"`{p}`" for p in run["server_problems"]) + ".")
    return "\n".join(lines)


def how_to_run() -> str:
    """The paragraph on what ``make load`` does and how to run it."""
    from bench.load import plan

    units = " and ".join(f"{cid} on unit {unit}" for cid, unit in plan.COMPONENTS)
    return (
        "How to run it: `make load` installs the `load` extra (Locust, websocket-client) and runs "
        "`python -m bench.load.run`: it migrates a fresh SQLite database in a temporary folder, seeds "
        "the steam-turbine example and starts `python -m app.serve` with `make run`'s command and "
        f"worker count, creates (or reuses) the assets `{plan.asset_name(0)}`, … ({units}, "
        f"`coupling_aware`, particle budget {plan.PARTICLE_BUDGET:,}) and runs `locust -f "
        "bench/load/locustfile.py --headless` against it; then the same against PostgreSQL when "
        "`RESONANCE_LOAD_POSTGRES_URL` is set or a throw-away cluster can be started from the "
        "installed binaries (a database given by URL is migrated and its `load-…` assets reused, their "
        "readings going on after the last stored cycles). Each user owns its assets, so its readings rise in "
        "cycles per component, "
        "and every reading carries a client id. The users mix JSON batches "
        f"({plan.BATCH_READINGS[0]}–{plan.BATCH_READINGS[1]} readings), NDJSON "
        f"({plan.NDJSON_LINES[0]}–{plan.NDJSON_LINES[1]} lines), WebSocket messages "
        f"({plan.WS_MESSAGES[0]}–{plan.WS_MESSAGES[1]} per connection, each round trip a `WS` request "
        "of its own), batches sent again with their ids (which must come back as duplicates), and reads "
        f"of state, RUL and history, waiting {plan.WAIT_S[0]:g}–{plan.WAIT_S[1]:g} s between tasks. "
        "Afterwards the driver reads every asset's measurements back over the API and checks that no "
        "acknowledged one is lost or stored twice and that no answer was a 5xx; it exits non-zero "
        "otherwise. A request answered 5xx or not at all is sent again with the same ids (up to four "
        "times); readings still without an answer may or may not be stored, and count as neither. "
        "A short smoke: `make load LOAD_ARGS='--users 5 --seconds 10 --assets 20'` (it "
        "prints its figures, and writes this section only when given `--doc docs/benchmarks.md`). "
        "Percentiles are exact, over every request of the run."
    )


def render_section(runs: Sequence[Mapping[str, Any]], meta: Mapping[str, Any],
                   skipped: Sequence[str] = ()) -> str:
    """The whole ``## Load test (Locust)`` section (heading included, ending with a newline)."""
    parts = [
        SECTION_HEADING,
        "",
        f"`{meta['command']}` on {meta['date']} (UTC), {meta['machine']}. "
        "Locust and the service share the machine (loopback only).",
        "",
        how_to_run(),
        "",
    ]
    for run in runs:
        parts += [render_run(run), ""]
    for note in skipped:
        parts += [f"* {note}", ""]
    return "\n".join(parts).rstrip("\n") + "\n"


def replace_section(text: str, section: str, heading: str = SECTION_HEADING,
                    before: str = BEFORE_HEADING) -> str:
    """``text`` with the section starting at ``heading`` replaced by ``section``.

    The old section runs to the next ``## `` heading. Without one, ``section`` goes before
    ``before`` (a ``## `` heading), or at the end when that is absent too.
    """
    section = section.rstrip("\n") + "\n\n"
    lines = text.splitlines(keepends=True)

    def heading_at(i: int, title: str) -> bool:
        return lines[i].rstrip("\r\n").rstrip() == title

    start = next((i for i in range(len(lines)) if heading_at(i, heading)), None)
    if start is not None:
        end = next((j for j in range(start + 1, len(lines)) if lines[j].startswith("## ")), len(lines))
        tail = "".join(lines[end:])
        head = "".join(lines[:start])
        return head + (section if tail else section.rstrip("\n") + "\n") + tail
    where = next((i for i in range(len(lines)) if heading_at(i, before)), None)
    if where is None:
        body = text.rstrip("\n")
        return (body + "\n\n" if body else "") + section.rstrip("\n") + "\n"
    return "".join(lines[:where]) + section + "".join(lines[where:])
