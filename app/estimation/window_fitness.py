"""The fitness WOA migration maximises in the filter: the window log-likelihood (SPEC §4.2).

A particle fits the recent data well when its Paris parameters explain the
last L measurements, not only the current one.  Its fitness,
:func:`window_log_likelihood`, is Σ_j ln p(y_j | â_j) over the window: â at the
current measurement is the particle's predicted crack, and the earlier â_j come
from a deterministic back-prediction (:func:`back_predict`) that integrates the
Paris law backwards from it over the window gaps with the candidate's own
(log10 C, m) and disturbance u, floored at :data:`MIN_CRACK_M`.  During one
migration only (log10 C, m) of a whale change, so :class:`WindowFitness` keeps
the rest (ln a, the current-measurement term) per whale and, for the plate,
replaces the integrator by its closed form; the optimiser itself is
:mod:`app.estimation.woa`.

Under a declared load history (SPEC §7.1, §7.3) a window gap is, per candidate,
the creation-load cycles k_j(m) it is worth (:func:`~app.estimation.load_history.
reference_cycles_between`), so a load change inside the window moves the
back-prediction and not the fitness of the rate that explains it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from app.estimation.arrays import Array
from app.estimation.config import LikelihoodName
from app.estimation.integration import MIN_CRACK_M, PowerLawRate
from app.estimation.load_history import LoadSchedule, check_schedule, reference_cycles_between
from app.estimation.observation import log_likelihood


def back_predict(model, a: Array, log_coef: Array, m: Array, gaps: list[float | Array]) -> list[Array]:
    """Crack lengths obtained by integrating da/dN backwards over successive gaps.

    Uses the filter's own integrator (:mod:`app.estimation.integration`) with
    negative gaps: exact for the plate, sub-stepped on the shape factor
    otherwise; floored at a tiny positive crack (a back-prediction that would
    need a crack ≤ 0 fits badly either way).  ``gaps[j]`` is the cycle gap from
    the previous (later) point; returns one array per gap, latest first.
    """
    rate = model.power_law_rate(log_coef, m)
    x = np.log(np.maximum(a, MIN_CRACK_M))
    out: list[Array] = []
    for gap in gaps:
        if np.ndim(gap):  # per-particle creation-load cycles: the same integral, the rate scaled by k_i/k_max
            top = float(np.max(gap))
            if top > 0.0:
                scaled = model.power_law_rate(log_coef + np.log(np.maximum(gap, 1e-300) / top), m)
                x = model.integrate_log_crack(x, scaled, -top, floor_m=MIN_CRACK_M)
        else:
            x = model.integrate_log_crack(x, rate, -float(gap), floor_m=MIN_CRACK_M)
        out.append(np.exp(x))
    return out


def window_log_likelihood(
    model,
    a: Array,
    log10_c: Array,
    m: Array,
    u: Array | float,
    window: Array,
    kind: LikelihoodName,
    loads: LoadSchedule = (),
) -> Array:
    """WOA fitness: Σ_j ln p(y_j | â_j) over the window (SPEC §4.2).

    ``window`` is (L, 3) rows (cycles, y, sigma), oldest first; its last row is
    the current measurement, where â = a.  Earlier â_j come from
    :func:`back_predict` with the candidate's own parameters and u, through the
    declared ``loads`` (ratios L/L_ref, SPEC §7.1).
    """
    fit = log_likelihood(float(window[-1, 1]), a, float(window[-1, 2]), kind)
    if window.shape[0] > 1:
        cycles = window[:, 0]
        loads = check_schedule(loads)  # once: each gap then bisects it
        gaps = [reference_cycles_between(loads, float(cycles[j]), float(cycles[j + 1]), m)
                for j in range(window.shape[0] - 2, -1, -1)]
        log_coef = model.log_rate_coefficient(log10_c, u)
        with np.errstate(over="ignore", under="ignore", divide="ignore", invalid="ignore"):
            past = back_predict(model, a, log_coef, m, gaps)
        for j, a_j in zip(range(window.shape[0] - 2, -1, -1), past, strict=True):
            fit += log_likelihood(float(window[j, 1]), a_j, float(window[j, 2]), kind)
    return fit


class WindowFitness:
    """:func:`window_log_likelihood` for WOA candidates, with the per-particle constants cached (SPEC §4.2).

    During one migration only (log10 C, m) of a whale change; its crack a and
    disturbance u do not.  So the current-measurement term ln p(y_L | a) and
    ln a are computed once per whale subset.  For a geometry without shape
    factor (the plate) the back-prediction is the closed form of
    :mod:`app.estimation.integration` with the cumulative gap G_j to the
    current point: with k = 1 − m/2 and z = G_j·(da/dN)/a at the current crack,
    ln(â_j/a) = log1p(−k·z)/k (→ −z for k = 0), floored at
    :data:`MIN_CRACK_M`; one exp per candidate gives (da/dN)/a for every j.
    Other geometries, and a rate with a correction g(a), use :func:`window_log_likelihood`; :meth:`full` uses the same
    closed form over the whole cloud and keeps its per-particle constants for the subset.
    """

    def __init__(self, model, a: Array, u: Array | float, window: Array, kind: LikelihoodName,
                 fit_now: Array | None = None, loads: LoadSchedule = ()) -> None:
        """``fit_now``: ln p(y_L | a) of the window's last row, when the caller has it already;
        ``loads``: the declared load history as ratios L/L_ref (SPEC §7.1)."""
        self.model, self.a, self.window, self.kind = model, np.asarray(a, dtype=float), window, kind
        self.loads = check_schedule(loads)
        self.u = np.broadcast_to(np.asarray(u, dtype=float), self.a.shape)
        cycles = window[:, 0]
        #: cumulative gaps back from the current point, one per earlier row (oldest first)
        self.back_cycles = [float(cycles[-1] - cycles[j]) for j in range(window.shape[0] - 1)]
        self._idx: NDArray[np.intp] | None = None
        self._log_a_all: Array | None = None
        self._fit_now_all: Array | None = fit_now

    def full(self, log10_c: Array, m: Array) -> Array:
        """Fitness of the whole cloud at its current parameters."""
        if self.model.geometry.has_shape_factor or self.model.correction is not None:
            return window_log_likelihood(self.model, self.a, log10_c, m, self.u, self.window, self.kind, self.loads)
        self._log_a_all = np.log(np.maximum(self.a, MIN_CRACK_M))
        if self._fit_now_all is None:
            self._fit_now_all = log_likelihood(float(self.window[-1, 1]), self.a, float(self.window[-1, 2]), self.kind)
        return self._closed_form(log10_c, m, self._log_a_all, self.u, self._fit_now_all)

    def _prepare(self, idx: NDArray[np.intp]) -> None:
        a = self.a[idx]
        self._idx, self._a_sub, self._u_sub = idx, a, self.u[idx]
        # full() ran: take the subset of its constants
        if self._log_a_all is not None and self._fit_now_all is not None:
            self._log_a, self._fit_now = self._log_a_all[idx], self._fit_now_all[idx]
            return
        self._log_a = np.log(np.maximum(a, MIN_CRACK_M))
        self._fit_now = log_likelihood(float(self.window[-1, 1]), a, float(self.window[-1, 2]), self.kind)

    def __call__(self, cand: Array, idx: NDArray[np.intp]) -> Array:
        """Fitness of candidates ``cand`` (k, 3) = (crack, log10 C, m) for the particles ``idx``."""
        if self._idx is not idx:
            self._prepare(idx)
        log10_c, m = cand[:, 1], cand[:, 2]
        if self.model.geometry.has_shape_factor or self.model.correction is not None:
            return window_log_likelihood(self.model, self._a_sub, log10_c, m, self._u_sub, self.window, self.kind,
                                         self.loads)
        return self._closed_form(log10_c, m, self._log_a, self._u_sub, self._fit_now)

    def _closed_form(self, log10_c: Array, m: Array, log_a: Array, u: Array, fit_now: Array) -> Array:
        """The plate's window fitness from ln a, u and the current-measurement term."""
        if not self.back_cycles:
            return fit_now.copy()
        fit = fit_now  # a new array from the first earlier row on (fit_now is not written)
        rate = PowerLawRate(self.model.geometry, self.model.log_rate_coefficient(log10_c, u), m)
        with np.errstate(over="ignore", under="ignore", divide="ignore", invalid="ignore"):
            e = rate.relative_rate_exponent(log_a, None)
            np.exp(e, out=e)  # (da/dN)/a per cycle at the current crack
            floor = math.log(MIN_CRACK_M)
            for j, cyc in enumerate(self.back_cycles):
                back: Array | float = cyc
                if self.loads:  # the gap back to row j in creation-load cycles, per candidate (SPEC §7.1)
                    back = reference_cycles_between(self.loads, float(self.window[j, 0]), float(self.window[-1, 0]), m)
                g = rate.log_growth(e * -back)  # ln(â_j/a), the closed form run backwards
                g += log_a
                np.fmax(g, floor, out=g)
                np.exp(g, out=g)
                ll = log_likelihood(float(self.window[j, 1]), g, float(self.window[j, 2]), self.kind)
                if j == 0:
                    fit = np.add(fit_now, ll, out=ll)
                else:
                    fit += ll
        return fit
