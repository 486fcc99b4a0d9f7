"""How a method's disturbance u is carried forward over the remaining life (SPEC §4.3, §6).

A :class:`DisturbanceForecast` holds a level, a deviation that reverts with its memory
(:func:`reverting_time_change`, the time change of the quadrature's hitting times) and
the future fluctuation (:func:`spread_by_disturbance` in the quadrature,
:func:`advance_disturbance` step by step in the stochastic path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from app.estimation.arrays import Array


def advance_disturbance(fc: DisturbanceForecast, level: Array, dev: Array, dt: float, reference_cycles: float,
                        rng: np.random.Generator) -> tuple[Array, Array]:
    """One step of the disturbance's own dynamics: exact OU for the deviation, random walk for the level."""
    if fc.memory_cycles is not None:
        phi = math.exp(-dt / fc.memory_cycles)
        dev = dev * phi
        if fc.stationary_sd > 0.0:
            dev += fc.stationary_sd * math.sqrt(1.0 - phi * phi) * rng.standard_normal(dev.shape)
    if fc.walk_scale > 0.0:
        level = level + fc.walk_scale * math.sqrt(dt / reference_cycles) * rng.standard_normal(level.shape)
    return level, dev


@dataclass(frozen=True)
class DisturbanceForecast:
    """How a method's disturbance u evolves over the remaining life (SPEC §4.3, §6).

    u(t) = ``level`` + ``deviation``·e^{−t/memory} in expectation: the level is
    held (a persistent bias, or a random walk's current value), the deviation
    reverts to it with the disturbance's memory (``memory_cycles`` = 1/κ; None
    holds the deviation too).  The stochastic RUL adds the innovations:
    ``stationary_sd`` of a mean-reverting (Ornstein–Uhlenbeck) deviation, or
    ``walk_scale`` (per ΔN_ref) of a random-walk level.  Arrays are per particle.
    """

    level: Array | float = 0.0
    deviation: Array | float = 0.0
    memory_cycles: float | None = None
    stationary_sd: float = 0.0
    walk_scale: float = 0.0
    #: whether the quadrature spreads the hitting times by the future fluctuation
    #: (:func:`spread_by_disturbance`): only for a disturbance whose dynamics are a process in
    #: cycles (an explicit memory); docs/rul.md gives the measurement behind it
    spread_in_quadrature: bool = False

    def held(self) -> Array | float:
        """The u a hitting-time quadrature holds constant: the level, plus a deviation that never reverts."""
        if self.memory_cycles is None:
            return _add(self.level, self.deviation)
        return self.level

    def reverting(self) -> bool:
        return self.memory_cycles is not None and bool(np.any(np.asarray(self.deviation) != 0.0))

    def fluctuates(self) -> bool:
        """Whether u has future innovations (a stationary OU sd, or a random-walk scale)."""
        return (self.memory_cycles is not None and self.stationary_sd > 0.0) or self.walk_scale > 0.0


def _add(x: Array | float, y: Array | float) -> Array | float:
    if np.ndim(y) == 0 and float(y) == 0.0:
        return x
    if np.ndim(x) == 0 and float(x) == 0.0:
        return y
    return np.add(x, y)


#: Largest |deviation| the time change takes (e^5 ≈ 150 × the rate; beyond it is no forecast).
MAX_DEVIATION = 5.0
#: Newton iterations of :func:`reverting_time_change` (it converges in 3–6).
TIME_CHANGE_ITERATIONS = 30


def _series_terms(delta_max: float) -> int:
    """Terms of Σ δⁿ/(n·n!) needed for 1e-13 relative accuracy at |δ| ≤ ``delta_max``."""
    n, term = 1, delta_max
    while term > 1e-13 and n < 60:
        n += 1
        term *= delta_max / n * (n - 1) / n
    return n


def reverting_time_change(t_held: ArrayLike, deviation: ArrayLike, memory_cycles: float) -> Array:
    """Hitting time when the rate carries a reverting factor e^{δ·e^{−t/M}} (SPEC §4.3, §6).

    With the level held, the crack follows its held-u path in the operational
    time τ(t) = ∫₀ᵗ exp(δ e^{−s/M}) ds, so the hitting time T solves
    τ(T) = t_held.  Expanding the exponential,
    τ(T) = T + M·Σ_{n≥1} δⁿ(1 − e^{−nT/M})/(n·n!), solved by Newton's method
    (τ' = exp(δ e^{−T/M}) > 0), vectorised over particles; δ = 0 gives T = t_held
    exactly, and +inf stays +inf.
    """
    t = np.asarray(t_held, dtype=float)
    d = np.clip(np.broadcast_to(np.asarray(deviation, dtype=float), t.shape), -MAX_DEVIATION, MAX_DEVIATION)
    if not (math.isfinite(memory_cycles) and memory_cycles > 0):
        raise ValueError("memory_cycles must be a positive number of cycles")
    live = np.isfinite(t) & (d != 0.0) & (t > 0.0)
    out = t.copy()
    if not live.any():
        return out
    tl, dl = t[live], d[live]
    terms = _series_terms(float(np.abs(dl).max()))
    # the series Σ_{n≥1} zⁿ/(n·n!) as polynomial coefficients (no constant term)
    coef = np.array([0.0] + [1.0 / (n * math.factorial(n)) for n in range(1, terms + 1)])
    total = np.polynomial.polynomial.polyval(dl, coef)  # Σ δⁿ/(n·n!)
    # start: the deviation fully spent (late) or not at all (early), whichever is nearer
    x = np.where(tl > memory_cycles, tl - memory_cycles * total, tl * np.exp(-dl)) / memory_cycles
    x = np.maximum(x, 0.0)
    target = tl / memory_cycles
    for _ in range(TIME_CHANGE_ITERATIONS):
        q = np.exp(-x)
        # Σ δⁿ(1 − qⁿ)/(n·n!) = total − Σ (δq)ⁿ/(n·n!)
        g = x + total - np.polynomial.polynomial.polyval(dl * q, coef)
        step = (g - target) / np.exp(dl * q)
        x = np.maximum(x - step, 0.0)
        if float(np.max(np.abs(step) / np.maximum(x, 1e-300))) < 1e-12:
            break
    out[live] = x * memory_cycles
    return out


def fluctuation_build_up(t: ArrayLike, deviation: ArrayLike, memory_cycles: float) -> Array:
    """J(T) = ∫₀ᵀ exp(δ e^{−s/M})·e^{−2s/M} ds, in closed series form (used by :func:`expected_hitting_times`).

    With z = e^{−s/M}: J = M·∫_q^1 z·e^{δz} dz, q = e^{−T/M}, and
    ∫_q^1 z e^{δz} dz = Σ_{n≥0} δⁿ(1 − q^{n+2})/(n!·(n+2)); δ = 0 gives (M/2)(1 − e^{−2T/M}).
    """
    t = np.asarray(t, dtype=float)
    d = np.clip(np.broadcast_to(np.asarray(deviation, dtype=float), t.shape), -MAX_DEVIATION, MAX_DEVIATION)
    q = np.exp(-np.where(np.isfinite(t), t, np.inf) / memory_cycles)
    terms = _series_terms(float(np.abs(d).max())) + 2 if d.size else 2
    coef = np.array([1.0 / (math.factorial(n) * (n + 2)) for n in range(terms + 1)])
    series = np.polynomial.polynomial.polyval(d, coef) - q**2 * np.polynomial.polynomial.polyval(d * q, coef)
    return memory_cycles * series


def expected_hitting_times(t_held: ArrayLike, forecast: DisturbanceForecast, with_fluctuation: bool) -> Array:
    """Hitting times along the expected operational time E τ(T) = ∫₀ᵀ E e^{u(s) − level} ds (SPEC §4.3, §6).

    The deviation reverts (:func:`reverting_time_change`).  With ``with_fluctuation`` (the
    quadrature that also spreads the times, :func:`spread_by_disturbance`) the OU deviation's
    future fluctuation counts in the mean as well: u(s) given its current value δ is normal
    with variance σ²(1 − e^{−2s/M}), so E e^{u(s)} = exp(δe^{−s/M} + ½σ² − ½σ²e^{−2s/M}).  The
    constant ½σ² divides the held time by e^{σ²/2} before the time change (e^u is convex: a
    fluctuating rate is faster on average than its mean path); the build-up −½σ²e^{−2s/M}
    adds ½σ²·J(T)/exp(δe^{−T/M}) cycles (:func:`fluctuation_build_up`, first order in σ²).
    Without a fluctuation this is the time change alone, bit for bit.
    """
    t = np.asarray(t_held, dtype=float)
    memory = forecast.memory_cycles
    half_var = 0.5 * forecast.stationary_sd**2 if with_fluctuation and memory is not None else 0.0
    if half_var > 0.0:
        t = t * math.exp(-half_var)
    if memory is not None and forecast.reverting():
        t = reverting_time_change(t, forecast.deviation, memory)
    if half_var > 0.0 and memory is not None:
        dev = np.clip(np.broadcast_to(np.asarray(forecast.deviation, dtype=float), t.shape),
                      -MAX_DEVIATION, MAX_DEVIATION)
        live = np.isfinite(t) & (t > 0.0)
        slope = np.exp(dev * np.exp(-np.where(live, t, 0.0) / memory))
        t = np.where(live, t + half_var * fluctuation_build_up(np.where(live, t, 0.0), dev, memory) / slope, t)
    return t


#: Three-point Gauss–Hermite rule for a standard normal: exact for polynomials of degree ≤ 5.
HERMITE_NODES = np.array([-math.sqrt(3.0), 0.0, math.sqrt(3.0)])
HERMITE_WEIGHTS = np.array([1.0 / 6.0, 2.0 / 3.0, 1.0 / 6.0])


def integrated_disturbance_sd(t: ArrayLike, forecast: DisturbanceForecast, reference_cycles: float) -> Array:
    """sd of ∫₀ᵗ (u(s) − E u(s)) ds, the future fluctuation of the disturbance over a life t.

    OU deviation started at its current value (memory M, stationary sd τ):
    Var = τ²M²·[2(x − 1 + e^{−x}) − (1 − e^{−x})²], x = t/M.  Random-walk level
    (scale σ per ΔN_ref, diffusion σ²/ΔN_ref): Var = σ²t³/(3ΔN_ref).  The two add.
    """
    t = np.asarray(t, dtype=float)
    var = np.zeros_like(t)
    with np.errstate(invalid="ignore", over="ignore"):
        if forecast.memory_cycles is not None and forecast.stationary_sd > 0.0:
            mem = forecast.memory_cycles
            x = t / mem
            ex = np.exp(-x)
            var += (forecast.stationary_sd * mem) ** 2 * (2.0 * (x + np.expm1(-x)) - (1.0 - ex) ** 2)
        if forecast.walk_scale > 0.0:
            var += forecast.walk_scale ** 2 * t ** 3 / (3.0 * reference_cycles)
    return np.sqrt(np.maximum(var, 0.0))


def spread_by_disturbance(times: Array, weights: Array, forecast: DisturbanceForecast,
                          reference_cycles: float) -> tuple[Array, Array]:
    """The quadrature's hitting times spread by the disturbance's future fluctuation (SPEC §4.3, §6).

    ``times`` are the roots T of the expected operational time (:func:`expected_hitting_times`).
    A fluctuation adds I = ∫ (u − E u) ds to the operational time, I ~ N(0, sd²)
    (:func:`integrated_disturbance_sd`), so the hitting time is t/A with A, the path's mean
    rate factor, log-normal of log-sd r = sd/T about its mean: the hitting time is
    T·exp(r²/2 − r·Z), Z standard normal, whose median T·e^{r²/2} lies above T (a sum of
    log-normal rates is skewed right).  Each particle becomes three, at the three-point
    Gauss–Hermite nodes of Z with the rule's weights: deterministic, reproducible, with the
    mixture's first five moments of the normal exact.  Finite times only; 0 and +inf stay.
    """
    sd = integrated_disturbance_sd(times, forecast, reference_cycles)
    finite = np.isfinite(times) & (times > 0)
    rel = np.where(finite, sd / np.where(finite, times, 1.0), 0.0)
    log_factor = 0.5 * rel[:, None] ** 2 - rel[:, None] * HERMITE_NODES[None, :]
    spread = np.where(finite[:, None], times[:, None] * np.exp(log_factor), times[:, None])
    return spread.ravel(), (weights[:, None] * HERMITE_WEIGHTS[None, :]).ravel()
