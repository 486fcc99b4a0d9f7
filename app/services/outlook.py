"""What the asset page draws of a component's future (docs/ui.md, "Asset"): the crack's predictive band
from the clock to the critical length, and the RUL histogram with its tail clipped.

Both come from the quadrature RUL under the component's default duty (the one ``GET …/rul`` assumes):
for crack lengths a_k from the posterior's 5 % quantile up to the critical length, every particle's
cycles to reach a_k (``Estimator.rul_distribution(a_crit=a_k)``). A particle's crack grows with the
cycles, so the crack exceeds a_k at N cycles from the clock exactly when its hitting time of a_k is at
most N: the q-quantile of the hitting times of a_k is where the crack's (1 − q)-quantile reaches a_k.
The band's edges at the 5 % and 95 % quantiles (a 90 % band) and its median therefore meet the
critical length at the end of life's 5 %, 50 % and 95 % quantiles, which the RUL gives. Nothing here
is stored; the engine is only read.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.estimation import Estimator
from app.estimation.rul.distribution import RulDistribution
from app.estimation.stats import weighted_quantiles

#: crack lengths the band is computed at (geometrically spaced: a crack grows slowest while small)
LEVELS = 24
#: the band's quantiles of the hitting times: its upper edge, median and lower edge
BAND = (0.05, 0.5, 0.95)
#: the histogram is drawn up to this quantile of the RUL; what lies past it is counted in a note
TAIL = 0.995
BINS = 30


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _quantiles(dist: RulDistribution, levels: tuple[float, ...]) -> list[float | None]:
    return [_num(q) for q in weighted_quantiles(dist.times, dist.weights, levels)]


def histogram(dist: RulDistribution) -> dict[str, Any]:
    """The RUL distribution's histogram up to its :data:`TAIL` quantile (or its largest finite time,
    when more than 1 − TAIL of it never fails): ``edges`` and ``counts`` (fractions of the whole),
    ``beyond`` (the finite mass past the last edge), ``never`` (the mass that never fails) and the
    5 %, 50 % and 95 % quantiles (cycles from the clock; null where that quantile never fails)."""
    times, weights = np.asarray(dist.times, dtype=float), np.asarray(dist.weights, dtype=float)
    weights = weights / weights.sum()
    finite = np.isfinite(times)
    never = float(weights[~finite].sum())
    q05, q50, q95, tail = _quantiles(dist, (0.05, 0.5, 0.95, TAIL))
    if not finite.any():
        return {"edges": [], "counts": [], "beyond": 0.0, "never": never, "clipped_at": None,
                "q05": q05, "q50": q50, "q95": q95}
    ft, fw = times[finite], weights[finite]
    lo = float(ft.min())
    hi = tail if tail is not None else float(ft.max())
    if not hi - lo > 1e-9 * max(abs(hi), 1.0):
        hi = lo + max(1.0, 1e-6 * abs(lo))
    inside = ft <= hi
    counts, edges = np.histogram(ft[inside], bins=BINS, range=(lo, hi), weights=fw[inside])
    return {"edges": [float(e) for e in edges], "counts": [float(c) for c in counts],
            "beyond": float(fw[~inside].sum()), "never": never,
            "clipped_at": hi if tail is not None and float(ft.max()) > hi else None,
            "q05": q05, "q50": q50, "q95": q95}


def outlook(est: Estimator) -> dict[str, Any] | None:
    """A component's future as the asset page draws it (module docstring); None when its RUL cannot be
    computed (a load history too long to join the duty)."""
    try:
        dist = est.rul_distribution()
    except ValueError:
        return None
    c = est.cloud
    w = c.weights()
    a_crit = float(est.model.a_crit)
    start = float(weighted_quantiles(c.a, w, [BAND[0]])[0])
    clock = float(est.as_of_cycles)
    band: dict[str, list[float | None]] = {"q05": [], "q50": [], "q95": []}
    levels: list[float] = []
    if 0.0 < start < a_crit:
        for a_k in np.geomspace(start, a_crit, LEVELS)[:-1]:
            levels.append(float(a_k))
            for key, q in zip(band, _quantiles(est.rul_distribution(a_crit=float(a_k)), BAND), strict=True):
                band[key].append(q)
    levels.append(a_crit)
    for key, q in zip(band, _quantiles(dist, BAND), strict=True):
        band[key].append(q)
    eol = {key: None if v[-1] is None else clock + v[-1] for key, v in band.items()}
    return {"as_of_cycles": clock, "last_reading_cycles": float(c.cycles), "critical_crack_m": a_crit,
            "levels_m": levels, "cycles": band, "eol_cycles": eol, "histogram": histogram(dist)}
