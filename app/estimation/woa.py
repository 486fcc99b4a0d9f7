"""Whale Optimisation Algorithm particle migration (SPEC §4.2).

After the prediction step the worst-fitting particles are moved toward regions
that explain the recent data better, with the Whale Optimisation Algorithm of
Mirjalili & Lewis (2016).  Particles are whales in normalised coordinates
z = (x − x̄)/sd (weighted cloud mean and sd per coordinate; a coordinate with
sd = 0 is fixed and never moves).  For t = 1..T, ``a = 2 − 2t/T`` and, per
whale and coordinate, ``A = 2a·r1 − a``, ``C = 2·r2``; per whale ``p ~ U(0,1)``
and ``l ~ U(−1,1)``, spiral constant b = 1:

- p < 0.5, |A| < 1: encircle the best, z' = z* − A·|C·z* − z|;
- p < 0.5, |A| ≥ 1: search around a random whale z_r, z' = z_r − A·|C·z_r − z|;
- p ≥ 0.5: spiral, z' = |z* − z|·e^{b·l}·cos(2πl) + z*.

(|A| is judged per coordinate, as in the reference implementation.)  Only the
worst fraction q of the cloud moves; a move is accepted only when it improves
the whale's fitness (greedy), and candidates are clipped into per-particle
boxes (the filter passes "crack ≥ its previous value" and the parameter
supports) intersected with a trust box of ±3 weighted sd around the cloud
mean: the window likelihood is nearly flat along the log10 C–m ridge, and
without the box greedy moves drift along it into implausible tails.  The best whale z* is updated whenever a move beats it.  The loop
runs over the T iterations only; everything inside is vectorised over whales.

The fitness used by the filter, :func:`window_log_likelihood`, is the
log-likelihood of the last L measurements under a deterministic
back-prediction of each candidate (crack at the current measurement, Paris
parameters, disturbance) to the earlier measurement times of the window.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from app.estimation.config import WOAConfig
from app.estimation.integration import PowerLawRate
from app.estimation.observation import log_likelihood
from app.estimation.stats import effective_sample_size, normalise_log_weights

Array = NDArray[np.float64]
Fitness = Callable[[Array, NDArray[np.intp]], Array]

SPIRAL_B = 1.0
#: Smallest crack the back-prediction may reach (keeps ln a finite).
MIN_CRACK_M = 1e-12


def fitness_ess(logw: Array, fitness: Array) -> float:
    """ESS of the cloud reweighted by its window fitness: (Σ v)²/Σ v², v_i = w_i·e^{fitness_i}.

    High when the particles' parameters explain the recent window about
    equally well (nothing to migrate), low when a part of the cloud fits it
    badly; ``trigger_ess`` compares it with N.
    """
    try:
        w = normalise_log_weights(np.add(logw, fitness))
    except ValueError:  # no particle with a finite fitness
        return 0.0
    return effective_sample_size(w)


def worst_indices(fitness: Array, fraction: float) -> NDArray[np.intp]:
    """Indices of the ceil(q·N) particles with the lowest fitness (unordered)."""
    n = fitness.size
    k = min(n, max(1, int(math.ceil(fraction * n))))
    if k == n:
        return np.arange(n)
    return np.argpartition(fitness, k - 1)[:k]


def whale_migration(
    x: Array,
    fitness: Array,
    weights: Array,
    fitness_fn: Fitness,
    lower: Array,
    upper: Array,
    cfg: WOAConfig,
    rng: np.random.Generator,
    trust: float = 3.0,
    movable: NDArray[np.bool_] | None = None,
) -> tuple[Array, Array, NDArray[np.intp]]:
    """Move the worst fraction of the cloud by WOA with greedy acceptance (SPEC §4.2).

    ``x`` (N, d) physical coordinates, ``fitness`` (N,), ``weights`` (N,) the
    normalised weights used for the normalisation, ``fitness_fn(X, idx)`` the
    fitness of candidates X for the particles ``idx`` (always the same index
    array within one call, so it may cache per-particle quantities), ``lower``
    (N, d) or (d,) and ``upper`` (d,) the boxes, further narrowed to a trust box
    of ± ``trust`` weighted sd around the cloud mean (lower bounds win a
    conflict).  Random numbers are drawn for the free coordinates only, one
    ``random`` call per iteration (the random whale is floor(U·N) of one more
    uniform row) and one single-precision row for the spiral's l.  The
    iterations work on the worst-fraction subset only (free coordinates as
    (d_free, k) rows) and scatter back once.  Returns the new x, its fitness and the indices of the
    particles that moved at least once.
    """
    x = np.array(x, dtype=float, copy=True)
    fitness = np.array(fitness, dtype=float, copy=True)
    xt = np.ascontiguousarray(x.T)  # (d, N): per-coordinate rows, contiguous reductions
    center = xt @ weights
    dev = xt - center[:, None]
    dev *= dev
    spread = np.sqrt(np.clip(dev @ weights, 0.0, None))
    fixed = ~(xt.max(axis=1) > xt.min(axis=1)) | ~(spread > 0.0)
    if movable is not None:
        fixed |= ~np.asarray(movable, dtype=bool)
    cols = np.flatnonzero(~fixed)
    if cols.size == 0:
        return x, fitness, np.empty(0, dtype=np.intp)
    center, scale = center[cols][:, None], spread[cols][:, None]
    idx = worst_indices(fitness, cfg.worst_fraction)
    k, d, n = idx.size, cols.size, x.shape[0]
    # candidate buffer (d_all, k); its transpose is the (k, d_all) F-ordered candidate matrix
    cand_t = np.ascontiguousarray(x[idx].T)
    x_free = cand_t[cols]  # (d_free, k) accepted physical coordinates
    z = x_free - center
    z /= scale
    f = fitness[idx]
    low = lower[idx][:, cols].T if np.ndim(lower) == 2 else np.asarray(lower, dtype=float)[cols][:, None]
    hi = np.minimum(np.asarray(upper, dtype=float)[cols][:, None], center + trust * scale)
    lo = np.maximum(low, center - trust * scale)
    hi = np.maximum(hi, lo)
    best = int(np.argmax(fitness))
    z_best = ((xt[cols, best] - center[:, 0]) / scale[:, 0])[:, None]
    f_best = float(fitness[best])
    moved = np.zeros(k, dtype=bool)
    n_iter = int(cfg.iterations)
    big_a = np.empty((d, k))
    shrink = np.empty((d, k))
    spiral = np.empty((d, k))
    swirl = np.empty(k, dtype=np.float32)
    near = np.empty((d, k), dtype=bool)
    two_pi = np.float32(2.0 * math.pi)
    x_all = np.ascontiguousarray(xt[cols])  # (d_free, N) physical rows for the random-whale picks
    for t in range(1, n_iter + 1):
        a = 2.0 - 2.0 * t / n_iter
        draws = rng.random((2 * d + 2, k))  # A, C, p and the random-whale pick
        # the spiral factor e^{b·l}·cos(2πl) of a random l only scales a move: single precision suffices
        ell = rng.random(k, dtype=np.float32)
        np.multiply(draws[:d], 2.0 * a, out=big_a)
        big_a -= a
        big_c = draws[d : 2 * d]
        big_c *= 2.0
        ell *= 2.0
        ell -= 1.0
        pick_u = draws[2 * d + 1]
        pick_u *= n
        pick = pick_u.astype(np.intp)  # floor(U·N): uniform on 0..N−1 (U < 1)
        # z of the random whales, from the physical cloud (only k of them are needed)
        target = np.take(x_all, pick, axis=1)
        target -= center
        target /= scale
        # encircle the best (|A| < 1) or search around a random whale (|A| ≥ 1)
        np.abs(big_a, out=shrink)
        np.less(shrink, 1.0, out=near)
        target = np.where(near, z_best, target)
        np.multiply(big_c, target, out=shrink)
        shrink -= z
        np.abs(shrink, out=shrink)
        shrink *= big_a
        np.subtract(target, shrink, out=shrink)
        np.multiply(ell, two_pi, out=swirl)
        np.cos(swirl, out=swirl)
        ell *= SPIRAL_B
        np.exp(ell, out=ell)
        swirl *= ell
        np.subtract(z_best, z, out=spiral)
        np.abs(spiral, out=spiral)
        spiral *= swirl
        spiral += z_best
        cand_free = np.where(draws[2 * d] < 0.5, shrink, spiral)
        cand_free *= scale
        cand_free += center
        np.maximum(cand_free, lo, out=cand_free)
        np.minimum(cand_free, hi, out=cand_free)
        cand_t[cols] = cand_free
        f_new = fitness_fn(cand_t.T, idx)
        better = f_new > f
        if better.any():
            x_free = np.where(better, cand_free, x_free)
            cand_free -= center
            cand_free /= scale
            z = np.where(better, cand_free, z)
            f = np.where(better, f_new, f)
            moved |= better
            top = int(np.argmax(f))
            if f[top] > f_best:
                z_best, f_best = z[:, top : top + 1].copy(), float(f[top])
    rows = idx[moved]
    sub = x[rows]
    sub[:, cols] = x_free[:, moved].T
    x[rows] = sub
    fitness[rows] = f[moved]
    return x, fitness, rows


def back_predict(model, a: Array, log_coef: Array, m: Array, gaps: list[float]) -> list[Array]:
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
    kind: str,
) -> Array:
    """WOA fitness: Σ_j ln p(y_j | â_j) over the window (SPEC §4.2).

    ``window`` is (L, 3) rows (cycles, y, sigma), oldest first; its last row is
    the current measurement, where â = a.  Earlier â_j come from
    :func:`back_predict` with the candidate's own parameters and u.
    """
    fit = log_likelihood(float(window[-1, 1]), a, float(window[-1, 2]), kind)
    if window.shape[0] > 1:
        cycles = window[:, 0]
        gaps = [float(cycles[j + 1] - cycles[j]) for j in range(window.shape[0] - 2, -1, -1)]
        log_coef = model.log_rate_coefficient(log10_c, u)
        with np.errstate(over="ignore", under="ignore", divide="ignore", invalid="ignore"):
            past = back_predict(model, a, log_coef, m, gaps)
        for j, a_j in zip(range(window.shape[0] - 2, -1, -1), past):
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

    def __init__(self, model, a: Array, u: Array | float, window: Array, kind: str,
                 fit_now: Array | None = None) -> None:
        """``fit_now``: ln p(y_L | a) of the window's last row, when the caller has it already."""
        self.model, self.a, self.window, self.kind = model, np.asarray(a, dtype=float), window, kind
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
            return window_log_likelihood(self.model, self.a, log10_c, m, self.u, self.window, self.kind)
        self._log_a_all = np.log(np.maximum(self.a, MIN_CRACK_M))
        if self._fit_now_all is None:
            self._fit_now_all = log_likelihood(float(self.window[-1, 1]), self.a, float(self.window[-1, 2]), self.kind)
        return self._closed_form(log10_c, m, self._log_a_all, self.u, self._fit_now_all)

    def _prepare(self, idx: NDArray[np.intp]) -> None:
        a = self.a[idx]
        self._idx, self._a_sub, self._u_sub = idx, a, self.u[idx]
        if self._log_a_all is not None:  # full() ran: take the subset of its constants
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
            return window_log_likelihood(self.model, self._a_sub, log10_c, m, self._u_sub, self.window, self.kind)
        return self._closed_form(log10_c, m, self._log_a, self._u_sub, self._fit_now)

    def _closed_form(self, log10_c: Array, m: Array, log_a: Array, u: Array, fit_now: Array) -> Array:
        """The plate's window fitness from ln a, u and the current-measurement term."""
        if not self.back_cycles:
            return fit_now.copy()
        fit: Array | None = None
        rate = PowerLawRate(self.model.geometry, self.model.log_rate_coefficient(log10_c, u), m)
        with np.errstate(over="ignore", under="ignore", divide="ignore", invalid="ignore"):
            e = rate.relative_rate_exponent(log_a, None)
            np.exp(e, out=e)  # (da/dN)/a per cycle at the current crack
            floor = math.log(MIN_CRACK_M)
            for j, cyc in enumerate(self.back_cycles):
                g = rate.log_growth(e * -cyc)  # ln(â_j/a), the closed form run backwards
                g += log_a
                np.fmax(g, floor, out=g)
                np.exp(g, out=g)
                ll = log_likelihood(float(self.window[j, 1]), g, float(self.window[j, 2]), self.kind)
                if fit is None:
                    fit = np.add(fit_now, ll, out=ll)
                else:
                    fit += ll
        return fit
