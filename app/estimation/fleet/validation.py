"""Cross-fitted calibration of a fleet fit: what a new member would have got (SPEC §6).

A fit's noise levels come from the likelihood (:mod:`app.estimation.fleet.likelihood`);
this module checks them the way a user meets them.  Each checked member is
tracked from its first reading with the fleet's settings and the prior fitted
on the *other* members (cross-fitted), by the default method of a fleet member
(``coupling_aware``); at 25, 50 and 75 % of its observed span its RUL to its
last reading is compared with the truth: the median absolute relative error,
the share of 90 % intervals that cover it, the median interval width relative
to the truth and the mean relative interval score (Gneiting & Raftery 2007),

    IS = (hi − lo) + (2/α)·(lo − y)⁺ + (2/α)·(y − hi)⁺,   α = 0.1,

divided by the true remaining cycles y.  The last reading stands in for the
failure crack, so members still in service are checked too.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from app.estimation.config import ModelConfig
from app.estimation.estimator import Estimator
from app.estimation.fleet.member import member_configs
from app.estimation.rul.summary import summarise_rul

#: Nominal coverage of the scored interval and its quantiles.
ALPHA = 0.1
QUANTILES = (ALPHA / 2, 0.5, 1 - ALPHA / 2)
STAGES = (0.25, 0.5, 0.75)
#: Readings per scored member at most (every k-th reading beyond that), to bound the cost.
MAX_SCORED_READINGS = 60
#: Relative figures are capped here, so a censored quantile (+inf) leaves the answer valid JSON.
SCORE_CAP = 1e3
#: The method a fleet member gets by default, and so the one checked.
CHECKED_METHOD = "coupling_aware"
#: A stage whose 90 % intervals cover fewer of the checked members than this is flagged: its
#: intervals are likely too narrow for a new member as well (the fit's ``coverage_warn_below``).
COVERAGE_WARN = 0.8


def interval_score(lo: float, hi: float, truth: float, alpha: float = ALPHA) -> float:
    """Interval score of a central (1 − α) interval [lo, hi] for ``truth`` (lower is better)."""
    return (hi - lo) + (2.0 / alpha) * max(lo - truth, 0.0) + (2.0 / alpha) * max(truth - hi, 0.0)


def _thin(cycles: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k = max(1, math.ceil(cycles.size / MAX_SCORED_READINGS))
    c, y = cycles[::k], values[::k]
    if c[-1] != cycles[-1]:  # keep the last reading: it is the target
        c, y = np.append(c, cycles[-1]), np.append(y, values[-1])
    return c, y


def member_records(model_cfg: ModelConfig, cycles: np.ndarray, values: np.ndarray, defaults: dict[str, Any],
                   n_particles: int,
                   seed: int) -> list[dict[str, float]]:
    """One record per stage for one member: relative error, coverage, width and interval score.

    ``model_cfg``, ``cycles`` and ``values`` are the member's model and readings; ``defaults``
    what a member copies from the cross-fitted fit (:func:`app.estimation.fleet.member.component_defaults`).
    """
    c, y = _thin(cycles, values)
    target, end = float(y[-1]), float(c[-1])
    model, estimator = member_configs(model_cfg.model_dump(mode="json", exclude_none=True), float(y[0]),
                                      defaults, CHECKED_METHOD)
    est = Estimator.create(model, estimator, n_particles=n_particles, seed=seed)
    records, k = [], 0
    for f in STAGES:
        until = c[0] + f * (end - c[0])
        while k < c.size - 1 and c[k] <= until:
            est.update(float(c[k]), float(y[k]))
            k += 1
        if est.updates == 0:
            continue
        truth = end - est.cycles
        if not truth > 0:
            continue
        dist = est.rul_distribution(a_crit=target)
        q = summarise_rul(dist, est.cycles, QUANTILES)["rul_cycles"]["quantiles"]
        lo = q[repr(QUANTILES[0])] or 0.0
        med, hi = q[repr(QUANTILES[1])], q[repr(QUANTILES[2])]
        med = math.inf if med is None else med
        hi = math.inf if hi is None else hi
        records.append({"stage": f, "relative_error": min(abs(med - truth) / truth, SCORE_CAP),
                        "covered": lo <= truth <= hi, "relative_width": min((hi - lo) / truth, SCORE_CAP),
                        "relative_interval_score": min(interval_score(lo, hi, truth) / truth, SCORE_CAP)})
    return records


def calibration_report(records: Sequence[dict[str, float]]) -> list[dict[str, float]]:
    """Per stage: members checked, median |relative error|, 90 % coverage, median width, mean score."""
    out = []
    for f in STAGES:
        rs = [r for r in records if r["stage"] == f]
        if not rs:
            continue
        out.append({"stage": f, "members": len(rs),
                    "median_relative_error": float(np.median([r["relative_error"] for r in rs])),
                    "coverage_90": float(np.mean([r["covered"] for r in rs])),
                    "median_relative_width": float(np.median([r["relative_width"] for r in rs])),
                    "mean_relative_interval_score": float(np.mean([r["relative_interval_score"] for r in rs]))})
    return out


