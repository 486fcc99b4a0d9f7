"""Fast tests of the fleet leave-one-out section's pure helpers (bench/fleet_loo.py): the metrics
of one prediction, the aggregation over specimens and the goal checks. No benchmark is run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.estimation.rul.distribution import RulDistribution
from bench import fleet_loo as F


def _rec(f: float, rel: float, covered: bool, width: float, score: float = 0.05, alpha: bool = True,
         interval: float = 0.4) -> dict:
    return {"fraction": f, "rel": rel, "covered": covered, "width": width, "crps": score, "alpha": alpha,
            "score": interval}


def _agg(err, cov, width) -> dict:
    return {f: {"err": e, "cov": c, "width": w, "crps": 0.05, "score": 0.4, "n": 10}
            for f, e, c, w in zip(F.FRACTIONS, err, cov, width, strict=True)} | {"alpha": 0.9}


def test_stage_record_on_a_uniform_sample():
    times = np.arange(1.0, 101.0)  # 1..100, equal weights
    r = F.stage_record(RulDistribution(times, np.ones_like(times)), 1000.0, 50.0, 0.5)
    assert r["fraction"] == 0.5 and r["true"] == 50.0
    assert r["rel"] == pytest.approx(abs(r["median"] - 50.0) / 50.0) and r["rel"] < 0.03
    assert r["covered"] is True
    assert r["width"] == pytest.approx(0.9 * 99 / 50.0, rel=0.05)
    # CRPS of a uniform on [0, 100] at its centre is 100/12 (discrete sample: close)
    assert r["crps"] == pytest.approx(100 / 12 / 50.0, rel=0.05)
    assert r["alpha"] is False  # only 20 % of the mass within ±20 % of 50
    far = F.stage_record(RulDistribution(times, np.ones_like(times)), 0.0, 500.0, 0.25)
    assert far["covered"] is False and far["rel"] == pytest.approx(0.9, abs=0.01)


def test_stage_record_with_censored_particles_has_infinite_scores():
    times = np.array([10.0, 20.0, np.inf, np.inf])
    r = F.stage_record(RulDistribution(times, np.ones(4)), 0.0, 15.0, 0.75)
    assert math.isinf(r["crps"]) and math.isinf(r["width"])


def test_aggregate_takes_medians_means_and_counts_per_stage():
    recs = [_rec(0.25, 0.1, True, 0.5, alpha=True), _rec(0.25, 0.3, False, 0.7, alpha=False),
            _rec(0.25, 0.2, True, 0.6, score=0.2), _rec(0.5, 0.04, True, 0.2)]
    a = F.aggregate(recs)
    assert a[0.25] == {"err": pytest.approx(0.2), "cov": pytest.approx(2 / 3), "width": pytest.approx(0.6),
                       "crps": pytest.approx(0.1), "score": pytest.approx(0.4), "n": 3}
    assert a[0.5]["n"] == 1 and 0.75 not in a
    assert a["alpha"] == pytest.approx(0.75)


def test_goal_misses_names_each_miss_and_its_size():
    assert F.goal_misses(_agg((0.07, 0.04, 0.06), (0.85, 0.97, 0.9), (0.40, 0.25, 0.30))) == []
    misses = F.goal_misses(_agg((0.091, 0.03, 0.05), (0.9, 0.6, 1.0), (0.3, 0.2, 0.33)))
    assert len(misses) == 4
    assert misses[0].startswith("median error at 25% 9.1% > 7%") and "by 2.1 points" in misses[0]
    assert "coverage at 50% 0.60 < 0.85 (short by 0.25)" in misses[1]
    assert "coverage at 75% 1.00 > 0.97 (over by 0.03)" in misses[2]
    assert "median width at 75% 0.33 > 0.30" in misses[3] and "10% over" in misses[3]
    assert F.goal_misses({"alpha": 1.0}) == [f"no predictions at {f:.0%}" for f in F.FRACTIONS]


def test_worse_than_pf_compares_within_the_same_prior_only():
    good = _agg((0.05, 0.04, 0.05), (0.9,) * 3, (0.3,) * 3)
    aggs = {("fleet", "pf"): good,
            ("fleet", "coupling_aware"): _agg((0.055, 0.045, 0.05), (0.9,) * 3, (0.3,) * 3),  # +10 %, +12.5 %
            ("independent", "pf"): _agg((0.2, 0.1, 0.1), (0.9,) * 3, (0.3,) * 3),
            ("independent", "coupling_aware"): _agg((0.15, 0.1, 0.1), (0.9,) * 3, (0.3,) * 3)}
    worse = F.worse_than_pf(aggs)
    assert worse == ["coupling_aware (fleet) at 50%: 4.5% against pf's 4.0% (+12%)"]


def test_goals_paragraph_puts_the_default_method_first_and_counts():
    ok = _agg((0.05, 0.03, 0.05), (0.9,) * 3, (0.3, 0.2, 0.25))
    bad = _agg((0.05, 0.05, 0.05), (0.9,) * 3, (0.3, 0.2, 0.25))
    aggs = {("fleet", "pf"): bad, ("fleet", "coupling_aware"): ok, ("independent", "pf"): bad}
    text = F.goals_paragraph(aggs).splitlines()
    assert text[0].startswith("* `coupling_aware` (the default method of a fleet asset): **meets every goal**")
    assert text[1].startswith("* `pf`: misses 1: median error at 50% 5.0% > 4%")
    assert text[2].endswith("no method is.")
    assert F.goal_count(aggs) == {"pf": 1, "coupling_aware": 0}


def test_rows_follow_the_header():
    row = F.rows({("fleet", "pf"): _agg((0.05, 0.03, 0.05), (0.9,) * 3, (0.3, 0.2, 0.25))})[0]
    assert len(row) == len(F.HEADER) and row[:4] == ["fleet", "pf", "5.0%", "0.90"]


def test_seed_average_means_each_figure_and_keeps_the_error_range():
    runs = [_agg((0.04, 0.05, 0.06), (0.8, 0.9, 1.0), (0.2, 0.3, 0.4)),
            _agg((0.06, 0.05, 0.02), (1.0, 0.9, 0.8), (0.4, 0.3, 0.2))]
    a = F.seed_average(runs)
    assert a[0.25]["err"] == pytest.approx(0.05) and a[0.25]["err_range"] == (0.04, 0.06)
    assert a[0.75] == {"err": pytest.approx(0.04), "cov": pytest.approx(0.9), "width": pytest.approx(0.3),
                       "crps": pytest.approx(0.05), "score": pytest.approx(0.4), "err_range": (0.02, 0.06), "n": 10}
    partial = [runs[0], {k: v for k, v in runs[1].items() if k != 0.5}]
    assert 0.5 not in F.seed_average(partial), "a stage is averaged only when every seed has it"


def test_seeds_paragraph_gives_a_row_per_method_and_judges_the_means():
    pf = F.seed_average([_agg((0.040, 0.05, 0.05), (0.8,) * 3, (0.2,) * 3),
                         _agg((0.044, 0.05, 0.05), (0.8,) * 3, (0.2,) * 3)])
    ca = F.seed_average([_agg((0.040, 0.05, 0.05), (0.9,) * 3, (0.3,) * 3),   # one seed +0 %, one +14 %:
                         _agg((0.050, 0.05, 0.05), (0.9,) * 3, (0.3,) * 3)])  # the mean is +7 %
    text = F.seeds_paragraph("Virkler", {("fleet", "pf"): pf, ("fleet", "coupling_aware"): ca}, (0, 1000))
    assert "2 filter seeds: the table's and moved by 1,000" in text
    assert "| coupling_aware | 4.5% | 4.0%–5.0% | 0.90 | 0.3 |" in text
    assert text.endswith("no method is.")
    ca_worse = F.seed_average([_agg((0.050, 0.05, 0.05), (0.9,) * 3, (0.3,) * 3)] * 2)
    text = F.seeds_paragraph("Virkler", {("fleet", "pf"): pf, ("fleet", "coupling_aware"): ca_worse}, (0, 1000))
    assert text.endswith("coupling_aware (fleet) at 25%: 5.0% against pf's 4.2% (+19%).")


def _fit(kept: bool) -> dict:
    """A stored fit's fields that members copy, with or without a disturbance."""
    noise = {"measurement_noise_m": 2.5e-5, "process_noise": 1e-4, "reference_cycles": 1000.0,
             "disturbance_scale": 0.2 if kept else 0.0, "disturbance_memory_cycles": 11_000.0 if kept else None,
             "without_disturbance": {"measurement_noise_m": 2.5e-5, "process_noise": 0.14}}
    return {"mean": [-9.9, 2.7], "cov": [[0.04, -0.013], [-0.013, 0.0045]], "noise": noise}


@pytest.mark.parametrize("kept", [True, False])
@pytest.mark.parametrize("method", ["pf", "pf_upi", "coupling_aware"])
def test_a_bench_fleet_member_is_built_as_the_service_builds_it(method: str, kept: bool):
    """fleet_configs gives the estimator the service stores for a ``from_fleet`` member (merged_estimator,
    then the creation defaults): the fit's memory when it keeps a disturbance, else 10·ΔN_ref."""
    from app.estimation.defaults import new_component_estimator
    from app.estimation.estimator_config import EstimatorConfig
    from app.estimation.fleet.member import component_defaults
    from app.services.fleet_priors import merged_estimator
    from bench import datasets

    fit = _fit(kept)
    model, est = F.fleet_configs(datasets.VIRKLER_MODEL, 0.009, fit, method)
    service = new_component_estimator(
        merged_estimator(EstimatorConfig.model_validate({"method": method}), component_defaults(fit, method), []),
        F.ModelConfig.model_validate(model))
    assert EstimatorConfig.model_validate(est) == service
    memory = EstimatorConfig.model_validate(est).disturbance_memory_cycles
    if method == "pf":
        assert memory is None
    else:
        assert memory == (11_000.0 if kept else 10 * 1000.0)


def test_stage_record_has_the_interval_score_relative_to_the_truth():
    times = np.arange(1.0, 101.0)
    inside = F.stage_record(RulDistribution(times, np.ones_like(times)), 0.0, 50.0, 0.5)
    assert inside["score"] == pytest.approx(inside["width"]), "a covered truth pays the width only"
    outside = F.stage_record(RulDistribution(times, np.ones_like(times)), 0.0, 200.0, 0.5)
    hi = 95.0  # about the 95 % quantile of 1..100
    assert outside["score"] == pytest.approx((outside["width"] * 200.0 + 20.0 * (200.0 - hi)) / 200.0, rel=0.02)


def test_sharpness_lines_need_the_width_and_the_coverage_band_at_each_stage():
    agg = _agg((0.04, 0.05, 0.06), (0.90, 0.98, 0.84), (0.25, 0.29, 0.33))
    lines = F.sharpness_lines(agg)
    assert [x.startswith("goal met") for x in lines] == [True, False, False]
    assert "interval score 0.400" in lines[0]
    wide = F.sharpness_lines(_agg((0.04,) * 3, (0.9,) * 3, (0.29, 0.30, 0.34)))
    assert [x.startswith("goal met") for x in wide] == [False, True, False]


def test_disturbance_width_is_the_log_normal_spread_of_the_integrated_ou():
    tau, memory, t = 0.2, 10_000.0, 60_000.0
    x = t / memory
    var = (tau * memory) ** 2 * (2 * (x - 1 + math.exp(-x)) - (1 - math.exp(-x)) ** 2)
    r = math.sqrt(var) / t
    expected = math.exp(r * r / 2) * 2 * math.sinh(1.6448536269514722 * r)
    assert F.disturbance_width(t, tau, memory) == pytest.approx(expected, rel=1e-9)
    assert F.disturbance_width(t / 3, tau, memory) > F.disturbance_width(t, tau, memory), \
        "a shorter remaining life is spread more, relative to itself"
    assert F.disturbance_width(t, 0.0, memory) == 0.0 and F.disturbance_width(t, tau, None) == 0.0
