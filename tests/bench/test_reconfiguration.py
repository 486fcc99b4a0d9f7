"""Fast tests of the Reconfiguration section (bench/reconfiguration.py): its settings are the §2.4 allocation,
its records have the shape the report reads, and a repaired session beats a fresh prior early in the second life.
A few paths at a few hundred particles (a few seconds); the figures themselves come from ``python -m bench``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.fram.allocation import allocate_particles, disturbance_scales
from bench import reconfiguration as R

#: The sign test's level: a one-sided binomial test that the repaired session wins on more than half the paths.
SIGN_TEST_ALPHA = 0.05


def sign_test_threshold(n: int, alpha: float = SIGN_TEST_ALPHA) -> int:
    """The least k with P(X ≥ k) ≤ alpha for X ~ Binomial(n, 1/2)."""
    for k in range(n + 1):
        if sum(math.comb(n, j) for j in range(k, n + 1)) / 2 ** n <= alpha:
            return k
    return n + 1


def test_the_revision_settings_are_the_coupling_allocation():
    s = R.revision_settings(R.BUDGET)
    for name, losses in (("before", R.LOSSES_BEFORE), ("after", R.LOSSES_AFTER)):
        assert s[name]["n"] == allocate_particles(R.BUDGET, R.UNITS, losses)[R.MONITORED]
        assert s[name]["scale"] == disturbance_scales(R.SIGMA_U, R.UNITS, losses)[R.MONITORED]
    # the drive gains a coupling: more particles, and it becomes the most coupled unit (the whole σ_u)
    assert s["after"]["n"] > s["before"]["n"]
    assert s["before"]["scale"] < s["after"]["scale"] == pytest.approx(R.SIGMA_U)


def test_the_revision_records_have_every_case_point_and_particle_count():
    budget = 600
    res = R.measure_revision(3, budget)
    settings = res["settings"]
    assert set(res["records"]) == set(R.REVISION_CASES)
    expected_n = {"declared": settings["after"]["n"], "no revision": settings["before"]["n"],
                  "fresh": settings["after"]["n"]}
    for case, records in res["records"].items():
        assert len(records) == 3
        for r in records:
            assert set(r) == set(R.REVISION_EVALS)
            for p in R.REVISION_EVALS:
                assert r[p]["n"] == expected_n[case]
                assert r[p]["rel"] >= 0 and r[p]["width"] > 0 and math.isfinite(r[p]["crps"])
    assert all(p.eol > max(R.REVISION_EVALS) for p in R.revision_paths(3)), "every point lies before failure"
    agg = R.revision_summary(res)
    comparisons = R.compare(res["records"], "declared", ("no revision", "fresh"), R.REVISION_EVALS, 1)
    assert len(comparisons) == 2 * len(R.REVISION_EVALS)
    assert all(c["verdict"] in ("holds", "within seed noise", "missed") and c["lo"] <= c["ratio"] <= c["hi"]
               for c in comparisons)
    assert set(agg) == {(c, p) for c in R.REVISION_CASES for p in R.REVISION_EVALS}


def test_the_runs_are_deterministic():
    a = R.measure_revision(2, 600)["records"]
    b = R.measure_revision(2, 600)["records"]
    assert a == b


def test_a_repaired_session_beats_a_fresh_prior_at_a_quarter_of_the_second_life():
    """On 12 fixed paths at N = 300 the repaired session's |relative RUL error| is below the fresh session's on
    more paths than a fair coin would give at the 5 % level (one-sided sign test), its median error and median
    interval width are lower, and its CRPS is lower on average."""
    n_paths = 12
    res = R.measure_renewal(n_paths, 300)
    assert set(res["records"]) == set(R.RENEWAL_CASES)
    rep = [r[0.25] for r in res["records"]["repair"]]
    fresh = [r[0.25] for r in res["records"]["fresh"]]
    wins = sum(a["rel"] < b["rel"] for a, b in zip(rep, fresh, strict=True))
    assert wins >= sign_test_threshold(n_paths), f"repair wins on {wins} of {n_paths} paths"
    assert np.median([r["rel"] for r in rep]) < np.median([r["rel"] for r in fresh])
    assert np.median([r["width"] for r in rep]) < np.median([r["width"] for r in fresh])
    assert np.mean([r["crps"] for r in rep]) < np.mean([r["crps"] for r in fresh])


def test_the_repair_happens_near_the_end_of_the_first_life_and_the_second_starts_from_a_fresh_crack():
    for first, n0, second in R.renewal_paths(3):
        assert n0 <= R.FIRST_LIFE_FRACTION * first.eol < n0 + R.READ_EVERY
        assert second.cycles[0] == n0 + R.READ_EVERY and second.eol > n0
        assert second.truth[0] < 0.5 * first.truth[-1]


def test_the_section_renders_its_verdicts():
    sec = R.render(R.measure_revision(2, 600), R.measure_renewal(2, 200))
    assert sec.title == "Reconfiguration"
    assert "**Is the declared revision at least as accurate" in sec.body
    assert "**Does the repaired session beat a fresh prior at 25 % of the second life?**" in sec.body
    assert any(line.startswith("reconfig renewal repair beats fresh at 25 %: ") for line in sec.summary)
    assert sec.headline and sec.headline[0].startswith("Reconfiguration")
