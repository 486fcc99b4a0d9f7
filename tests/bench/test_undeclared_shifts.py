"""Fast tests of the Undeclared shifts section (bench/undeclared_shifts.py): its load histories and paths, the
records and tables its core produces at tiny sizes, the goal lines and the do-no-harm verdicts.  The figures
themselves come from ``python -m bench``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench import datasets
from bench import undeclared_shifts as U

needs_data = pytest.mark.skipif(not (datasets.VIRKLER_CSV.is_file() and datasets.LU_MEEKER_CSV.is_file()),
                                reason="the real data (../shared/data) are absent")


def test_the_load_histories_and_their_nominal_lives():
    m = U.TRUE_M
    names = [s.name for s in U.SCENARIOS]
    assert names[0] == "constant" and len(U.STEPS) == 6 and names[-1].startswith("ramp")
    const, step, ramp = U.SCENARIOS[0], U.SCENARIOS[2], U.SCENARIOS[-1]
    assert const.damage(1.0) == 1.0
    # a step at 45 %: 0.45 + 0.55·ρ^m of the constant-load damage per nominal life
    assert step.damage(1.0) == pytest.approx(0.45 + 0.55 * 1.3 ** m)
    # the ramp is continuous at its ends and integrates (1 + 0.3 x)^m over its span
    assert ramp.damage(0.4) == pytest.approx(0.4)
    inner = 0.2 * (1.3 ** (m + 1) - 1) / (0.3 * (m + 1))
    assert ramp.damage(0.6) == pytest.approx(0.4 + inner)
    assert ramp.damage(1.0) == pytest.approx(0.4 + inner + 0.4 * 1.3 ** m)
    assert U.constant_life() == pytest.approx(3045, rel=1e-3)


def test_a_path_is_seeded_and_read_every_fortieth_of_its_life():
    model = U.plate()
    sc = U.SCENARIOS[5]  # −30 % at 45 %
    a, b = U.simulate(sc, 5, 3, model, 11), U.simulate(sc, 5, 3, model, 11)
    np.testing.assert_array_equal(a.measured, b.measured)
    assert a.life == pytest.approx(U.constant_life() / sc.damage(1.0))
    assert np.allclose(np.diff(a.cycles), a.gap) and 38 <= len(a.cycles) <= 42
    assert a.change_at == pytest.approx(0.45 * a.life)
    first = a.first_after
    assert a.cycles[first - 1] <= a.change_at < a.cycles[first]
    assert abs(a.eol / a.life - 1.0) < 0.1
    other = U.simulate(sc, 5, 3, model, 12)
    assert not np.array_equal(other.measured, a.measured)


def test_the_synthetic_core_on_tiny_sizes():
    syn = U.measure_synthetic(2, 2, ["pf"], 200, seed=5)
    again = U.measure_synthetic(2, 2, ["pf"], 200, seed=5)
    for variant in ("off", "on"):
        an = U.analyse(syn["pf", variant])
        assert an == U.analyse(again["pf", variant]), "the section is not reproducible"
        for sc in U.SCENARIOS:
            row = an[sc.name]
            assert row["paths"] == 2
            for kind, points in (("after", U.AFTER), ("life", U.STAGES)):
                for p in points:
                    s = row[kind, p]
                    assert 0 <= s["hits"] <= s["n"] <= 2 and (s["n"] == 0 or s["err"] >= 0)
            assert ("events" in row) == (not sc.changes)
            if sc.changes:
                assert 0 <= row["within"] <= row["detected"] <= 2 and row["false"] >= 0
    assert "control lives" in syn["pf", "on"] and "control lives" not in syn["pf", "off"]
    assert syn["pf", "off"]["constant"][0]["events"] == []
    events, lives = U.constant_alarms(syn["pf", "on"])
    assert lives == 4 and events >= 0
    lines = U.goal_lines(syn, None, {"off": 1e-3, "on": 1.2e-3}, method="pf")
    assert lines and all(g.startswith(("goal met: ", "MISS: ")) for g in lines)
    assert lines[-1].startswith("goal met: update at N = 10,000") and "1.20×" in lines[-1]
    sec = U.render(syn, None, {"off": 1e-3, "on": 1.2e-3}, 200, 2, True, 1.0, 5)
    assert sec.title == "Undeclared shifts" and "**Goals**" in sec.body and "seed 5" in sec.body
    assert sec.summary and sec.headline


def test_detection_reads_the_first_event_after_the_change():
    cycles = np.arange(100.0, 1100.0, 100.0)
    ev = lambda c, d, lo, hi: {"cycles": c, "direction": d, "change_between_cycles": [lo, hi], "ratio": 2.0}  # noqa: E731
    rec = {"cycles": cycles, "first": 4, "gap": 100.0, "change_at": 450.0,
           "events": [ev(300.0, "up", 100.0, 300.0), ev(700.0, "up", 400.0, 600.0), ev(900.0, "down", 700.0, 900.0)]}
    d = U.detection(rec)
    assert d["false"] == 1 and d["delay"] == 3 and d["holds"] is True and d["width"] == 2.0
    assert d["extra"] == 1 and d["opposite"] == 1 and d["ratio"] == 2.0
    assert U.detection(rec | {"events": []})["delay"] is None


def test_seed_noise_and_the_do_no_harm_verdicts():
    assert U.seed_noise([0.1], [0.1]) == 0.0
    # equal spreads of 0.01 around each mean: pooled sd 0.01, 2·se of the difference of 3-seed means
    noise = U.seed_noise([0.11, 0.12, 0.13], [0.10, 0.11, 0.12])
    assert noise == pytest.approx(2 * 0.01 * math.sqrt(2 / 3))
    rec = lambda rel, cov: {"records": [{"rel": rel, "covered": cov}] * 3}  # noqa: E731
    lives = [("Virkler", "independent")] * 4
    real = {"harm_seeds": (0, 1), "groups": [("Virkler", "independent")], "lives": lives,
            "harm": {("off", 0): [rec(0.10, True)] * 4, ("off", 1): [rec(0.12, True)] * 4,
                     ("on", 0): [rec(0.30, True)] * 4, ("on", 1): [rec(0.31, True)] * 4}}
    rows = U.harm_table(real)
    assert len(rows) == len(U.HARM_STAGES)
    assert all(not r["err_ok"] and r["cov_ok"] and r["n"] == 4 for r in rows)
    real["harm"]["on", 0] = [rec(0.11, True)] * 4
    real["harm"]["on", 1] = [rec(0.12, True)] * 4
    assert all(r["err_ok"] for r in U.harm_table(real))


@needs_data
def test_the_real_data_core_on_one_virkler_panel_and_the_lu_meeker_paths():
    real = U.measure_real(["coupling_aware"], 200, (0,), (), False, (0,))
    assert real["groups"] == [("Virkler", "independent"), ("Lu–Meeker", "independent")]
    counts = U.real_alarm_counts(real, "coupling_aware")
    assert counts["Virkler", "independent"][1] == 1 and counts["Lu–Meeker", "independent"][1] == 12
    rows = U.harm_table(real)
    assert len(rows) == 2 * len(U.HARM_STAGES) and all(r["noise_err"] == 0.0 for r in rows)
    assert {len(run["records"]) for run in real["harm"]["on", 0]} == {len(U.HARM_STAGES)}
