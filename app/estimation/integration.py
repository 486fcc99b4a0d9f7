"""Paris-law integration in the power-law variable (SPEC §3 transition).

Every supported geometry has ΔK(a) = K0·√a·F(a) with a slowly varying shape
factor F (F ≡ 1 for the infinite plate, √sec(πa/W) for ``mt``, f(α)/√α for
``ct``).  The Paris rate is then da/dN = κ·a^{m/2}·F(a)^m with
κ = C·e^u·K0^m, and with k = 1 − m/2 the variable Y = a^k obeys

    dY/dN = k·κ·F(a)^m,

which is *constant* for the plate: the plate transition is exact in one step,
a' = a·(1 + k·z)^{1/k}, z = ΔN·(da/dN)/a, i.e. ln(a'/a) = log1p(k·z)/k
(→ z as k → 0, m = 2).  For ``mt`` and ``ct`` only F^m varies along the step,
so the step is integrated in Y by the midpoint rule (RK4 for long gaps), and
the sub-step count is set by how much m·ln F changes over a sub-step — the
only part of the integrand not integrated exactly — instead of how much the
crack grows.  Relative error of a midpoint sub-step is about δ²/8 with δ the
change of m·ln F over it (docs/degradation_model.md gives the measured bounds).

Everything works on x = ln a.  A forward step with 1 + k·z ≤ 0 (m > 2: the
crack runs away to infinity inside the step) gives NaN/+inf, which callers map
to the geometry limit with ``np.fmin``; a backward step (negative ΔN) that
would reach a = 0 is mapped to a floor with ``np.fmax``.

A model-form correction g(a) of the log rate (:class:`RateCorrection`, SPEC §6)
multiplies the rate by e^{g(a)}; it enters exactly like the shape factor (the
non-power-law part of the log rate becomes m·ln F + g), so a corrected rate is
always sub-stepped, the count set by the change of m·ln F plus the total
variation of g over the gap.  Without a correction nothing here changes.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from app.estimation.arrays import Array
from app.estimation.geometry import Geometry

#: Smallest crack length the engine takes ln a of: cracks are floored here before the
#: logarithm (a plate crack of 0 never grows), and so is a backward integration that would reach a ≤ 0.
MIN_CRACK_M = 1e-12
#: Target change of m·ln F (the shape factor's share of the log rate) per sub-step.
SHAPE_VARIATION_PER_STEP = 0.01
#: Percentile of that change over the live particles that sets the sub-step count.
GROWTH_PERCENTILE = 0.99
#: Cap on the number of sub-steps of one transition (SPEC §3).
MAX_SUBSTEPS = 200
#: Up to this many sub-steps use the midpoint rule in Y, more use RK4 in Y.
MIDPOINT_MAX_SUBSTEPS = 8


class RateCorrection:
    """g(a), piecewise linear through the knots in a (``crack``) or ln a (``log_crack``) (SPEC §6).

    Constant outside the knots (the nearest end value), so the rate stays finite and
    continuous for every crack.  ``of_log_a`` takes x = ln a, the integrators' variable.
    """

    __slots__ = ("knots_m", "values", "variable", "log_knots", "_cum_tv")

    def __init__(self, knots_m, values, variable: str = "crack") -> None:
        self.knots_m = np.asarray(knots_m, dtype=float)
        self.values = np.asarray(values, dtype=float)
        if variable not in ("crack", "log_crack"):
            raise ValueError(f"variable must be 'crack' or 'log_crack', got {variable!r}")
        if (self.knots_m.ndim != 1 or self.knots_m.size < 2 or self.values.shape != self.knots_m.shape
                or not np.all(np.isfinite(self.knots_m)) or not np.all(np.isfinite(self.values))
                or self.knots_m[0] <= 0 or not np.all(np.diff(self.knots_m) > 0)):
            raise ValueError("a rate correction needs ≥ 2 positive, strictly increasing finite knots "
                             "and one finite value per knot")
        self.variable = variable
        self.log_knots = np.log(self.knots_m)
        #: cumulative total variation of g at the knots (g's variation between two cracks, exactly)
        self._cum_tv = np.concatenate(([0.0], np.cumsum(np.abs(np.diff(self.values)))))

    @classmethod
    def from_config(cls, cfg) -> "RateCorrection | None":
        """From a :class:`~app.estimation.config.RateCorrectionConfig` (None stays None)."""
        return None if cfg is None else cls(cfg.knots_m, cfg.values, cfg.variable)

    def of_log_a(self, x: Array) -> Array:
        """g at x = ln a."""
        if self.variable == "log_crack":
            return np.interp(x, self.log_knots, self.values)
        return np.interp(np.exp(x), self.knots_m, self.values)

    def __call__(self, a) -> Array:
        """g at the crack length a (m)."""
        a = np.asarray(a, dtype=float)
        if self.variable == "log_crack":
            with np.errstate(divide="ignore"):
                return np.interp(np.log(a), self.log_knots, self.values)
        return np.interp(a, self.knots_m, self.values)

    def variation_between(self, x0: Array, x1: Array) -> Array:
        """Total variation of g between ln a = x0 and x1 (either order); exact (g is piecewise linear)."""
        return np.abs(np.interp(x1, self.log_knots, self._cum_tv) - np.interp(x0, self.log_knots, self._cum_tv))


class PowerLawRate:
    """Per-particle constants of the rate in the power-law variable.

    ``b = ln(C·e^u) + m·ln K0`` and ``k = 1 − m/2``, so that
    ln((da/dN)/a) = b − k·x + m·ln F(a) (+ g(a) with a ``correction``) with x = ln a.
    """

    __slots__ = ("b", "k", "m", "zero_k", "correction")

    def __init__(self, geometry: Geometry, log_coef: Array, m: Array,
                 correction: RateCorrection | None = None) -> None:
        self.correction = correction
        m = np.asarray(m, dtype=float)
        self.m = m
        self.b = np.asarray(log_coef + m * geometry.log_k0_power_law, dtype=float)
        k = np.multiply(m, -0.5)
        k += 1.0
        self.k = k
        self.zero_k = np.count_nonzero(k) < k.size

    def log_growth(self, z: Array, out: Array | None = None) -> Array:
        """ln(a'/a) = log1p(k·z)/k for the Y-increment z (in units of Y/k·a^{-k}); z where k = 0."""
        t = np.multiply(self.k, z, out=out)
        np.log1p(t, out=t)
        t /= self.k
        if self.zero_k:
            np.copyto(t, z, where=self.k == 0.0)
        return t

    def relative_rate_exponent(self, x: Array, log_f: Array | None) -> Array:
        """b − k·x (+ m·ln F): the log of (da/dN)/a."""
        e = self.k * x
        np.subtract(self.b, e, out=e)
        if log_f is not None:
            e += self.m * log_f
        return e


def _z(rate: PowerLawRate, x: Array, log_f: Array | None, h: float) -> Array:
    """h·(da/dN)/a at (x, F): the Y-increment of a step of h cycles, in log1p units."""
    e = rate.relative_rate_exponent(x, log_f)
    np.exp(e, out=e)
    e *= h
    return e


def _log_f_at(geometry: Geometry, x: Array) -> Array:
    return geometry.log_shape_factor(np.exp(x))


def _midpoint_step(geometry: Geometry, rate: PowerLawRate, x: Array, h: float, log_f0: Array) -> tuple[Array, Array]:
    """One midpoint sub-step in Y; returns (ln growth, ln F at the midpoint)."""
    half = rate.log_growth(_z(rate, x, log_f0, 0.5 * h))
    half += x
    log_f_mid = _log_f_at(geometry, half)
    return rate.log_growth(_z(rate, x, log_f_mid, h)), log_f_mid


def _rk4_step(geometry: Geometry, rate: PowerLawRate, x: Array, h: float, log_f0: Array) -> Array:
    """One classical RK4 sub-step in Y (stages through a(Y)); returns ln growth."""
    w1 = _z(rate, x, log_f0, h)
    x2 = rate.log_growth(0.5 * w1)
    x2 += x
    w2 = _z(rate, x, _log_f_at(geometry, x2), h)
    x3 = rate.log_growth(0.5 * w2)
    x3 += x
    w3 = _z(rate, x, _log_f_at(geometry, x3), h)
    x4 = rate.log_growth(w3)
    x4 += x
    w4 = _z(rate, x, _log_f_at(geometry, x4), h)
    w2 += w3
    w2 *= 2.0
    w2 += w1
    w2 += w4
    w2 *= 1.0 / 6.0
    return rate.log_growth(w2, out=w3)


def substep_count(variation: Array, live: NDArray[np.bool_] | None = None) -> int:
    """Sub-steps so the 99th percentile (over live particles) of ``variation`` is ≤ the target per step.

    ``variation`` is the change of m·ln F over the whole gap; NaN (runaway)
    counts as 0.  Clipped to [1, MAX_SUBSTEPS]; 1 when no particle is live.
    """
    v = variation if live is None or live.all() else variation[live]
    if v.size == 0:
        return 1
    v = np.fmax(v, 0.0)
    k = min(v.size - 1, int(math.ceil(GROWTH_PERCENTILE * (v.size - 1))))
    q = float(np.partition(v, k)[k])
    if not math.isfinite(q):
        return MAX_SUBSTEPS
    return int(min(MAX_SUBSTEPS, max(1, math.ceil(q / SHAPE_VARIATION_PER_STEP - 1e-9))))


def _correction(rate: PowerLawRate) -> RateCorrection:
    """The correction g of a corrected rate (what the ``_extra`` integrators are for)."""
    if rate.correction is None:
        raise ValueError("the rate has no correction g(a)")
    return rate.correction


def _extra_term(geometry: Geometry, rate: PowerLawRate, x: Array) -> Array:
    """m·ln F(a) + g(a) at x = ln a: the part of the corrected log rate not in the power law."""
    t = _correction(rate).of_log_a(x)
    if geometry.has_shape_factor:
        t += rate.m * geometry.log_shape_factor(np.exp(x))
    return t


def _z_extra(rate: PowerLawRate, x: Array, extra: Array, h: float) -> Array:
    """h·(da/dN)/a at x with the non-power-law term ``extra`` (already multiplied out)."""
    e = rate.relative_rate_exponent(x, None)
    e += extra
    np.exp(e, out=e)
    e *= h
    return e


def _midpoint_step_extra(geometry: Geometry, rate: PowerLawRate, x: Array, h: float, extra0: Array
                         ) -> tuple[Array, Array, Array]:
    """Midpoint sub-step with a correction; returns (ln growth, the term at the midpoint, the midpoint)."""
    half = rate.log_growth(_z_extra(rate, x, extra0, 0.5 * h))
    half += x
    extra_mid = _extra_term(geometry, rate, half)
    return rate.log_growth(_z_extra(rate, x, extra_mid, h)), extra_mid, half


def _rk4_step_extra(geometry: Geometry, rate: PowerLawRate, x: Array, h: float, extra0: Array) -> Array:
    """RK4 sub-step in Y with a correction (as :func:`_rk4_step`)."""
    w1 = _z_extra(rate, x, extra0, h)
    x2 = rate.log_growth(0.5 * w1)
    x2 += x
    w2 = _z_extra(rate, x, _extra_term(geometry, rate, x2), h)
    x3 = rate.log_growth(0.5 * w2)
    x3 += x
    w3 = _z_extra(rate, x, _extra_term(geometry, rate, x3), h)
    x4 = rate.log_growth(w3)
    x4 += x
    w4 = _z_extra(rate, x, _extra_term(geometry, rate, x4), h)
    w2 += w3
    w2 *= 2.0
    w2 += w1
    w2 += w4
    w2 *= 1.0 / 6.0
    return rate.log_growth(w2, out=w3)


def _integrate_corrected(geometry: Geometry, rate: PowerLawRate, x: Array, cycles: float, clamp, upper_log: float
                         ) -> Array:
    """:func:`integrate_log_crack` for a rate with a correction g(a) (module docstring).

    Sub-steps from the change of m·ln F (twice its change to the midpoint, as without a
    correction) plus the total variation of g between the start and the midpoint's
    extrapolated end, so a kink of g inside the gap counts in full.
    """
    corr = _correction(rate)
    extra0 = _extra_term(geometry, rate, x)
    lg, extra_mid, half = _midpoint_step_extra(geometry, rate, x, cycles, extra0)
    with np.errstate(invalid="ignore"):
        end = 2.0 * half - x
        variation = corr.variation_between(x, end)
        if geometry.has_shape_factor:
            shape = (extra_mid - corr.of_log_a(half)) - (extra0 - corr.of_log_a(x))
            np.abs(shape, out=shape)
            shape *= 2.0
            variation += shape
    n = substep_count(variation, x < upper_log)
    if n == 1:
        lg += x
        return clamp(lg)
    h = cycles / n
    y = x
    for step in range(n):
        e0 = extra0 if step == 0 else _extra_term(geometry, rate, y)
        if n <= MIDPOINT_MAX_SUBSTEPS:
            lg, _, _ = _midpoint_step_extra(geometry, rate, y, h, e0)
        else:
            lg = _rk4_step_extra(geometry, rate, y, h, e0)
        lg += y
        y = clamp(lg)
    return y


def integrate_log_crack(
    geometry: Geometry, rate: PowerLawRate, x: Array, cycles: float, upper_log: float, lower_log: float | None = None
) -> Array:
    """ln a after ``cycles`` (negative: backwards) of noise-free Paris growth from x = ln a.

    Forward results are capped at ``upper_log`` (runaway → the cap); backward
    results are floored at ``lower_log``.  The plate is exact in one step;
    other geometries, and any rate with a correction g(a), take sub-steps from
    :func:`substep_count`.
    """
    forward = cycles > 0

    def clamp(y: Array) -> Array:
        if forward:
            return np.fmin(y, upper_log, out=y)
        return np.fmax(y, lower_log, out=y) if lower_log is not None else y

    if rate.correction is not None:
        return _integrate_corrected(geometry, rate, x, cycles, clamp, upper_log)
    if not geometry.has_shape_factor:
        lg = rate.log_growth(_z(rate, x, None, cycles))
        lg += x
        return clamp(lg)
    log_f0 = geometry.log_shape_factor(np.exp(x))
    lg, log_f_mid = _midpoint_step(geometry, rate, x, cycles, log_f0)
    variation = log_f_mid - log_f0
    np.abs(variation, out=variation)
    variation *= rate.m
    variation *= 2.0
    n = substep_count(variation, x < upper_log)
    if n == 1:
        lg += x
        return clamp(lg)
    h = cycles / n
    y = x
    for step in range(n):
        f0 = log_f0 if step == 0 else geometry.log_shape_factor(np.exp(y))
        if n <= MIDPOINT_MAX_SUBSTEPS:
            lg, _ = _midpoint_step(geometry, rate, y, h, f0)
        else:
            lg = _rk4_step(geometry, rate, y, h, f0)
        lg += y
        y = clamp(lg)
    return y
