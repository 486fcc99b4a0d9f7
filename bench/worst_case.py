"""Worst-case requests: every expensive request at its limit, timed (docs/security.md, "Limits").

The limits refuse, before any work starts, a request that would exceed them; this section
shows what a request just inside each one costs, so that the limits can be judged by what
they let through. It gathers the systems requests (:mod:`bench.worst_case_systems`) and the
estimation requests (:mod:`bench.worst_case_estimation`), each sent once to the application
in this process on a fresh SQLite database with the limits at their defaults, and adds a
reading under the most alert rules one asset may have. Seconds are wall time as the client
sees it, never asserted: a figure to compare between runs of this page.
"""

from __future__ import annotations

from typing import Any

from bench import worst_case_estimation, worst_case_systems
from bench.common import Section, table

#: particles of the component read under the most rules (the largest one component may have)
RULES_PARTICLES = 200_000


def _condition(k: int) -> dict[str, Any]:
    """The ``k``-th rule's condition: the three kinds in turn, each at its own level."""
    return [{"failure_probability": {"horizon_cycles": 1000.0 * (k + 1), "at_least": 0.99}},
            {"rul_quantile": {"q": 0.05, "at_most": 10.0 * (k + 1)}},
            {"crack_mean_m": {"at_least": 0.04 + 1e-4 * k}}][k % 3]


def rules_rows(client: Any, settings: Any) -> list[tuple[str, str, float]]:
    """One reading of a component under ``ALERT_RULES_PER_ASSET`` rules of every kind, at the
    largest particle count, against the same reading with no rule."""
    est = worst_case_estimation
    rows = []
    limit = settings.alert_rules_per_asset
    for rules in (0, limit):
        aid = est._asset(client, est.PLATE_MODEL, {"method": "pf", "n_particles": RULES_PARTICLES},
                         name=f"rules-{rules}")
        for k in range(rules):
            est._ok(client.post("/v1/alert-rules", json={"asset_id": aid, "condition": _condition(k)}), 201)
        readings = [(1000.0 * (i + 1), round(est.PLATE_A0 * (1 + 0.01 * (i + 1)), 9)) for i in range(2)]
        est._post(client, aid, readings[:1])
        seconds, _ = est._timed(est._post, client, aid, readings[1:])
        rows.append((f"reading, pf, N = {RULES_PARTICLES:,}, under {rules} alert rules",
                     f"ALERT_RULES_PER_ASSET = {limit}" if rules else "(no rule, for comparison)", seconds))
    return rows


def run(quick: bool = False) -> Section:
    from app.config import get_settings

    systems = worst_case_systems.worst_case_rows()
    estimation = [(r.request, r.limit, r.seconds) for r in worst_case_estimation.measure(quick)]
    with worst_case_estimation.in_process_service() as client:
        rules = rules_rows(client, get_settings())
    rows = systems + estimation + rules
    body = "\n\n".join([
        "Each expensive request at its limit (docs/security.md, \"Limits\"), sent once to the application in "
        "this process (`TestClient` on `create_app()`, a fresh SQLite database migrated by Alembic, every limit at "
        "its default); the wall time of that one request as the client sees it, its setup not counted. A request "
        "past a limit is refused before any work (the rows marked refused). The dashboard's page of a 300-unit "
        "complete graph (stored with the size limits raised, as a system stored before them would be) is the "
        "page that never finished before its drawing was bounded.",
        "**Systems**", table(["request", "limit", "seconds"], [[r, lim, f"{s:.2f}"] for r, lim, s in systems]),
        "**Estimation, fleets and pages**",
        table(["request", "limit", "seconds"], [[r, lim, f"{s:.2f}"] for r, lim, s in estimation]),
        "**Alert rules**", table(["request", "limit", "seconds"], [[r, lim, f"{s:.2f}"] for r, lim, s in rules]),
    ])
    # the setup of a system stored past the limits (as one stored before them) is no request the limits let in
    within = [row for row in rows if "past the limits" not in row[1] and "refused" not in row[0]]
    slowest = max(within, key=lambda row: row[2])
    summary = [f"worst case: slowest request within the limits {slowest[2]:.2f} s ({slowest[0]})"]
    summary += [f"worst case: {r}: {s:.2f} s" for r, _, s in estimation + rules]
    headline = [f"Worst-case requests: the slowest request within the limits takes {slowest[2]:.1f} s "
                f"({slowest[0]})."]
    return Section("Worst-case requests", body, summary, headline=headline)


if __name__ == "__main__":
    print(run().body)
