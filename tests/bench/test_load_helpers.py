"""The pure pieces of the load test (bench/load/): reconciliation, percentiles, the report, the readings."""

from __future__ import annotations

import math
from itertools import pairwise

import pytest

from bench.load import plan
from bench.load.results import (
    Reading,
    as_reading,
    percentile,
    reconcile,
    render_section,
    replace_section,
    route_rows,
)

RUN = "Lrun1-"


def r(k: int, asset: str = "a1", component: str = "rotor", value: float | None = None,
      prefix: str = RUN, mid: str | None = None) -> Reading:
    return Reading(asset, mid or f"{prefix}{component}-{k}", component, 50.0 * (k + 1),
                   0.0125 + k * 1e-6 if value is None else value)


def test_every_acknowledged_reading_stored_once_is_clean():
    sent = [r(k) for k in range(5)] + [r(k, asset="a2") for k in range(3)]
    rec = reconcile(sent, list(sent), run_prefix=RUN)
    assert rec.ok
    assert rec.summary() == {"acknowledged": 8, "stored": 8, "lost": 0, "changed": 0, "doubled": 0,
                             "unexpected": 0, "unanswered": 0, "unanswered_stored": 0}


def test_a_missing_reading_is_lost():
    sent = [r(k) for k in range(5)]
    rec = reconcile(sent, sent[:2] + sent[3:], run_prefix=RUN)
    assert not rec.ok
    assert rec.lost == [sent[2]]


def test_a_reading_stored_twice_is_doubled_by_id_and_by_cycles():
    sent = [r(k) for k in range(3)]
    rec = reconcile(sent, sent + [sent[1]], run_prefix=RUN)
    assert not rec.ok and not rec.lost
    assert ("id", "a1", sent[1].id, 2) in rec.doubled
    assert ("cycles", "a1", "rotor@100", 2) in rec.doubled


def test_the_same_cycles_under_another_id_is_doubled_too():
    sent = [r(0)]
    twin = Reading("a1", "other-id", "rotor", sent[0].cycles, sent[0].value)
    rec = reconcile(sent, sent + [twin], run_prefix=RUN)
    assert [d[0] for d in rec.doubled] == ["cycles"]


def test_other_content_under_an_acknowledged_id_is_changed():
    sent = [r(0), r(1)]
    stored = [sent[0], sent[1]._replace(value=0.02)]
    rec = reconcile(sent, stored, run_prefix=RUN)
    assert not rec.ok
    assert rec.changed == [(sent[1], stored[1])]


def test_unanswered_readings_may_be_stored_but_unknown_ones_may_not():
    acked, unanswered, stray = [r(0)], [r(1), r(2)], r(3)
    rec = reconcile(acked, [acked[0], unanswered[0]], unanswered, run_prefix=RUN)
    assert rec.ok and rec.unanswered == 2 and rec.unanswered_stored == 1
    rec = reconcile(acked, [acked[0], unanswered[0], stray], unanswered, run_prefix=RUN)
    assert not rec.ok and rec.unexpected == [stray]


def test_earlier_runs_count_for_doubling_only_and_repeated_acks_once():
    earlier = [r(k, prefix="Lrun0-") for k in range(3)]
    sent = [r(k) for k in range(3, 6)]
    rec = reconcile(sent + sent[:1], earlier + sent, run_prefix=RUN)
    assert rec.ok and rec.acknowledged == 3 and rec.stored == 3


def test_ledger_rows_become_readings():
    assert as_reading(["a1", "x", "rotor", 50, 0.0125, "json"]) == Reading("a1", "x", "rotor", 50.0, 0.0125)
    assert as_reading({"asset": "a1", "id": None, "component": "c", "cycles": "5", "value": 1}).cycles == 5.0


def test_percentile_interpolates_like_numpy():
    assert percentile([4.0, 1.0, 3.0, 2.0], 0.5) == pytest.approx(2.5)
    assert percentile(list(range(1, 101)), 0.99) == pytest.approx(99.01)
    assert percentile([7.0], 0.99) == 7.0
    assert math.isnan(percentile([], 0.5))
    with pytest.raises(ValueError):
        percentile([1.0], 1.5)


def test_route_rows_order_the_routes_and_add_up():
    times = {"GET /v1/assets/{asset_id}/state": [1.0, 3.0], "WS /v1/assets/{asset_id}/stream (message)": [2.0] * 4,
             "POST /v1/assets/{asset_id}/measurements (JSON batch)": [10.0]}
    rows = route_rows(times, {"GET /v1/assets/{asset_id}/state": 1},
                      {"WS /v1/assets/{asset_id}/stream (message)": 2}, seconds=2.0)
    assert [x["route"] for x in rows] == ["POST /v1/assets/{asset_id}/measurements (JSON batch)",
                                         "WS /v1/assets/{asset_id}/stream (message)",
                                         "GET /v1/assets/{asset_id}/state", "All"]
    assert rows[-1]["requests"] == 7 and rows[-1]["rps"] == 3.5
    assert rows[-1]["failures"] == 1 and rows[-1]["5xx"] == 2
    assert rows[2]["p50_ms"] == 2.0
    windowed = route_rows(times, {}, {}, seconds=2.0, in_window={"GET /v1/assets/{asset_id}/state": 1})
    assert windowed[2]["rps"] == 0.5 and windowed[0]["rps"] == 0.0
    assert windowed[-1]["requests"] == 7 and windowed[-1]["rps"] == 0.5


DOC = "# Benchmarks\n\n## 6. Fleet\n\ntext\n\n## Regression guard\n\nlines\n"


def test_the_section_goes_before_the_regression_guard_and_is_replaced_later():
    first = replace_section(DOC, "## Load test (Locust)\n\nold figures\n")
    assert first.index("## 6. Fleet") < first.index("## Load test (Locust)") < first.index("## Regression guard")
    second = replace_section(first, "## Load test (Locust)\n\nnew figures\n")
    assert "old figures" not in second and second.count("## Load test (Locust)") == 1
    assert second.index("new figures") < second.index("## Regression guard")
    assert second.endswith("## Regression guard\n\nlines\n")
    assert replace_section(second, "## Load test (Locust)\n\nnew figures\n") == second


def test_the_section_is_appended_without_a_regression_guard():
    out = replace_section("# B\n\ntext\n", "## Load test (Locust)\n\nx\n")
    assert out == "# B\n\ntext\n\n## Load test (Locust)\n\nx\n"
    last = replace_section(out, "## Load test (Locust)\n\ny\n")
    assert last == "# B\n\ntext\n\n## Load test (Locust)\n\ny\n"


def _run(ok: bool) -> dict:
    rows = route_rows({"GET /v1/assets/{asset_id}/state": [1.0]}, {}, {}, 1.0)
    return {"backend_title": "SQLite", "users": 5, "spawn_rate": 10, "seconds": 10, "assets": 20, "workers": 2,
            "database": "SQLite", "window_s": 10.0, "drain_s": 0.5, "routes": rows, "by_transport": {"json": 3},
            "resent": 1, "resent_applied": 0, "server_cpu_s": 9.0, "locust_cpu_s": 3.0, "five_xx": 0,
            "server_five_xx": 0, "refused": 0,
            "reconciliation": {"acknowledged": 3, "stored": 3, "lost": 0, "changed": 0, "doubled": 0 if ok else 1,
                               "unexpected": 0, "unanswered": 0, "unanswered_stored": 0},
            "checks": {"no measurement stored twice": ok}, "ok": ok}


def test_render_section_states_the_setting_and_a_failed_check():
    meta = {"command": "python -m bench.load.run", "date": "2026-01-01 00:00", "machine": "2 cores shared"}
    text = render_section([_run(True)], meta, ["PostgreSQL: skipped (none)."])
    assert text.startswith("## Load test (Locust)\n") and "2 cores shared" in text
    assert "5 users" in text and "Checks: passed" in text and "PostgreSQL: skipped" in text
    assert "**FAILED**: no measurement stored twice" in render_section([_run(False)], meta)


def test_readings_rise_per_component_and_carry_unique_ids():
    got = [plan.reading("load-000", "rotor", k, "Lx") for k in range(50)]
    assert all(m is not None for m in got)
    assert [m["cycles"] for m in got] == [plan.STEP_CYCLES * (k + 1) for k in range(50)]
    assert len({m["id"] for m in got}) == 50
    assert got == [plan.reading("load-000", "rotor", k, "Lx") for k in range(50)]  # deterministic
    assert all(abs(m["value"] - 0.0125) < 0.002 for m in got)
    assert plan.next_index(None) == 0
    assert plan.next_index(got[9]["cycles"]) == 10


def test_no_reading_past_the_stop_fraction_of_the_critical_crack():
    path = plan.CrackPath()
    assert path.limit == pytest.approx(plan.STOP_FRACTION * plan.CRITICAL_CRACK_M)
    path.limit = 0.01256  # a few hundred steps of growth from 12.5 mm
    k = 0
    while path.at(k) is not None:
        k += 1
    assert 10 < k < 5000
    assert path.at(k + 10) is None and path.at(k - 1) < path.limit
    assert all(a < b for a, b in pairwise(path.cracks))
