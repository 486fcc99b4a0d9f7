"""Remaining useful life from the weighted particles (SPEC §4.3).

The RUL of a particle is the number of cycles until its crack reaches a_crit.
The fast path integrates the Paris law backwards in closed form,
T_i = ∫_{a_i}^{a_crit} da / (C_i e^u ΔK(a)^{m_i}), by Gauss–Legendre quadrature
in the variable x = ln a (the integrand is smooth and close to exponential
there), vectorised as an N × nodes array.  The stochastic path simulates the
increment noise forward with the filter's own transition.  A method's
disturbance is carried forward by its :class:`DisturbanceForecast`: a level
held, a deviation that reverts with its memory (:func:`reverting_time_change`
in the quadrature) and, for a disturbance in cycles, its future fluctuation
(:func:`spread_by_disturbance`; simulated in the stochastic path).  Either way
the result is a weighted sample of hitting times, +inf where the crack never
reaches a_crit (within the horizon), summarised by
:func:`app.estimation.rul_summary.summarise_rul`; docs/rul.md states the
censoring semantics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.polynomial.legendre import leggauss
from numpy.typing import ArrayLike

from app.estimation.arrays import Array
from app.estimation.integration import MIN_CRACK_M, RateCorrection
from app.estimation.paris import Disturbance, ParisModel

#: Composite Gauss–Legendre rule on [0, 1] in x = ln a: panels × nodes per panel.
#: One 16-node panel integrates ln a spans up to 1 µm → 1 m with m = 10 to ~2e-7
#: (the integrand is near-exponential in ln a, where a single high-order rule excels).
QUADRATURE_PANELS = 1
QUADRATURE_NODES = 16
#: Cap on the number of steps of a stochastic RUL simulation.
MAX_STOCHASTIC_STEPS = 2000
#: A simulated step costs at least what this many particles cost: its fixed part (the shape
#: factor's sub-steps of a ``ct`` or ``mt`` step, some 30 µs each) outweighs the particles' (a few
#: ns each per sub-step) below several thousand of them.  The unit of :func:`stochastic_work`.
STEP_COST_PARTICLES = 5_000


def _unit_rule(panels: int, nodes: int) -> tuple[Array, Array]:
    """Composite Gauss–Legendre nodes and weights on [0, 1]."""
    x, w = leggauss(nodes)
    t = ((np.arange(panels)[:, None] + 0.5 * (x[None, :] + 1.0)) / panels).ravel()
    return t, np.tile(w, panels) / (2.0 * panels)


_NODES, _WEIGHTS = _unit_rule(QUADRATURE_PANELS, QUADRATURE_NODES)


def hitting_cycles_quadrature(
    model: ParisModel,
    a: ArrayLike,
    log10_c: ArrayLike,
    m: ArrayLike,
    u: Disturbance = 0.0,
    a_crit: float | None = None,
) -> Array:
    """Deterministic hitting time of a_crit per particle (SPEC §4.3 fast path).

    T_i = ∫ a·exp(−ln(C_i e^u) − m_i·lnΔK(a) − g(a)) d(ln a) over [ln a_i, ln a_crit]
    with a fixed composite Gauss–Legendre rule (g the model's rate correction, 0 without one;
    with one the span is split at g's knots, :func:`_hitting_cycles_corrected`).  0 for particles at or above
    a_crit; +inf where the rate vanishes.  ``u`` is held constant over the life.
    ``a_crit`` defaults to the model's and is capped at the geometry limit.
    """
    a_c = model.a_crit if a_crit is None else float(a_crit)
    if not (math.isfinite(a_c) and a_c > 0):
        raise ValueError(f"a_crit must be a positive length, got {a_crit!r}")
    a_c = min(a_c, model.upper_limit_m)
    a, log_coef, m = np.broadcast_arrays(
        np.asarray(a, dtype=float),
        model.log_rate_coefficient(log10_c, u),
        np.asarray(m, dtype=float),
    )
    if a.ndim != 1:
        raise ValueError("particles must be 1-d arrays")
    x0 = np.log(np.maximum(a, MIN_CRACK_M))
    if model.correction is not None:
        return _hitting_cycles_corrected(model, model.correction, x0, log_coef, m, math.log(a_c))
    span = np.maximum(math.log(a_c) - x0, 0.0)
    x = span[:, None] * _NODES[None, :]
    x += x0[:, None]
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        integrand = model.geometry.log_delta_k_from_log_a(x)
        integrand *= -m[:, None]
        integrand += x
        integrand -= log_coef[:, None]
        np.exp(integrand, out=integrand)
        t = integrand @ _WEIGHTS
        t *= span
    return np.where(span > 0.0, t, 0.0)


def cycles_between_cracks(model: ParisModel, lo: float, hi: float, log10_c: ArrayLike, m: ArrayLike,
                          u: Disturbance = 0.0) -> Array:
    """Per particle, the cycles from a crack ``lo`` to a crack ``hi`` (both the same for every particle).

    :func:`hitting_cycles_quadrature`'s rule on the span [ln lo, ln hi] (``hi`` capped at the
    geometry limit; 0 when lo ≥ hi), but with ln ΔK taken once at its 16 nodes, the span being
    common to all particles: what changing critical cracks under a duty cost (SPEC §7.4).  With
    a rate correction g(a) it is :func:`hitting_cycles_quadrature` from ``lo`` (split at g's knots).
    """
    log_coef, mm = np.broadcast_arrays(model.log_rate_coefficient(log10_c, u), np.asarray(m, dtype=float))
    if not (math.isfinite(lo) and lo > 0):
        raise ValueError(f"lo must be a positive length, got {lo!r}")
    hi = min(float(hi), model.upper_limit_m)
    if not lo < hi:
        return np.zeros(log_coef.shape)
    if model.correction is not None:
        return hitting_cycles_quadrature(model, np.full(log_coef.shape, float(lo)), log10_c, mm, u, hi)
    x0 = math.log(lo)
    span = math.log(hi) - x0
    x = x0 + span * _NODES
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        integrand = np.multiply.outer(-mm, model.geometry.log_delta_k_from_log_a(x))
        integrand += x
        integrand -= log_coef[..., None]
        np.exp(integrand, out=integrand)
        t = integrand @ _WEIGHTS
    t *= span
    return t


def _hitting_cycles_corrected(model: ParisModel, corr: RateCorrection, x0: Array, log_coef: Array, m: Array,
                              x_crit: float) -> Array:
    """:func:`hitting_cycles_quadrature` with the rate correction g(a) (SPEC §6).

    g is piecewise linear with kinks at its knots, which a single Gauss–Legendre rule
    integrates poorly; the span [ln a_i, ln a_crit] is therefore split at the knots that
    lie inside it (the same knots for every particle) and the 16-node rule is applied on
    each piece: N × (knots inside + 1) × 16 integrand values, smooth on every piece.
    """
    inner = corr.log_knots[(corr.log_knots > float(np.min(x0, initial=x_crit))) & (corr.log_knots < x_crit)]
    edges = np.concatenate(([-np.inf], inner, [x_crit]))
    # per particle, piece j covers [clip(edge_j), clip(edge_{j+1})] inside [x0_i, x_crit]
    lo_edges = np.clip(edges[None, :-1], x0[:, None], x_crit)
    hi_edges = np.clip(edges[None, 1:], x0[:, None], x_crit)
    length = np.maximum(hi_edges - lo_edges, 0.0)                    # N × P
    x = lo_edges[:, :, None] + length[:, :, None] * _NODES[None, None, :]   # N × P × nodes
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        integrand = model.geometry.log_delta_k_from_log_a(x)
        integrand *= -m[:, None, None]
        integrand += x
        integrand -= log_coef[:, None, None]
        integrand -= corr.of_log_a(x)
        np.exp(integrand, out=integrand)
        integrand[np.broadcast_to((length == 0.0)[:, :, None], integrand.shape)] = 0.0  # empty pieces
        t = np.einsum("ipk,k,ip->i", integrand, _WEIGHTS, length)
    return np.where(x0 < x_crit, t, 0.0)


def hitting_cycles_stochastic(
    model: ParisModel,
    a: ArrayLike,
    log10_c: ArrayLike,
    m: ArrayLike,
    u: "Disturbance | DisturbanceForecast",
    rng: np.random.Generator,
    horizon_cycles: float,
    step_cycles: float | None = None,
    a_crit: float | None = None,
) -> Array:
    """Monte-Carlo hitting time of a_crit with the process noise (SPEC §4.3 ``stochastic``).

    ``u`` is a constant disturbance or a :class:`DisturbanceForecast`, whose
    dynamics (reversion and innovations) are simulated step by step with the crack.

    Each particle is propagated with :meth:`ParisModel.transition` in steps of
    ``step_cycles`` (default ΔN_ref, enlarged so there are at most 2000 steps;
    the last step is shortened to end at the horizon).  The crossing time inside
    the step where a particle fails is its deterministic hitting time rescaled
    by that step's noise factor.  +inf if not failed by the horizon.
    """
    step = step_length(model, horizon_cycles, step_cycles)
    fc = u if isinstance(u, DisturbanceForecast) else DisturbanceForecast(level=u)
    dev0 = fc.deviation if fc.memory_cycles is not None else 0.0
    a, log10_c, m, level, dev = (
        np.array(v, dtype=float)
        for v in np.broadcast_arrays(np.asarray(a, float), np.asarray(log10_c, float), np.asarray(m, float),
                                     np.asarray(fc.held(), float), np.asarray(dev0, float))
    )
    moving = fc.memory_cycles is not None or fc.walk_scale > 0.0
    a_c = model.a_crit if a_crit is None else min(float(a_crit), model.upper_limit_m)
    times = np.full(a.shape, np.inf)
    times[a >= a_c] = 0.0
    alive = np.flatnonzero(a < a_c)
    x, lc, mm, lv, dv = a[alive], log10_c[alive], m[alive], level[alive], dev[alive]
    now = 0.0
    while alive.size and now < horizon_cycles:
        dt = min(step, horizon_cycles - now)
        uu = lv + dv if moving else lv
        x_new, g = model.transition(x, lc, mm, uu, dt, rng)
        hit = x_new >= a_c
        if hit.any():
            times[alive[hit]] = now + crossing_time(model, x[hit], x_new[hit], g[hit], lc[hit], mm[hit], uu[hit], dt,
                                                    a_c)
            keep = ~hit
            alive, x_new, lc, mm, lv, dv = alive[keep], x_new[keep], lc[keep], mm[keep], lv[keep], dv[keep]
        if moving and alive.size:
            lv, dv = advance_disturbance(fc, lv, dv, dt, model.reference_cycles, rng)
        x = x_new
        now += dt
    return times


def step_length(model: ParisModel, horizon_cycles: float, step_cycles: float | None) -> float:
    """The step of :func:`hitting_cycles_stochastic`: ``step_cycles`` (default ΔN_ref), enlarged so
    that at most MAX_STOCHASTIC_STEPS steps reach the horizon."""
    if not (math.isfinite(horizon_cycles) and horizon_cycles > 0):
        raise ValueError("horizon_cycles must be a positive finite number of cycles")
    step = model.reference_cycles if step_cycles is None else float(step_cycles)
    if not (math.isfinite(step) and step > 0):
        raise ValueError("step_cycles must be a positive finite number of cycles")
    return max(step, horizon_cycles / MAX_STOCHASTIC_STEPS)


def stochastic_steps(model: ParisModel, horizon_cycles: float, step_cycles: float | None = None) -> int:
    """Steps :func:`hitting_cycles_stochastic` takes to ``horizon_cycles`` (at most
    MAX_STOCHASTIC_STEPS, and one more for round-off); 0 for a horizon of 0."""
    if horizon_cycles == 0:
        return 0
    return min(math.ceil(horizon_cycles / step_length(model, horizon_cycles, step_cycles)),
               MAX_STOCHASTIC_STEPS + 1)


def stochastic_work(model: ParisModel, n_particles: int, horizon_cycles: float) -> int:
    """The cost of a stochastic RUL of ``n_particles`` to ``horizon_cycles``, in particle-steps:
    its steps (:func:`stochastic_steps`) × max(N, STEP_COST_PARTICLES)."""
    return stochastic_steps(model, horizon_cycles) * max(int(n_particles), STEP_COST_PARTICLES)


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


def crossing_time(
    model: ParisModel, x: Array, x_new: Array, g: Array, lc: Array, m: Array, u: Array, dt: float,
    a_crit: float | None = None,
) -> Array:
    """Cycles into a step at which a particle crossed a_crit.

    The step's noise factor ε = Δa/(g·e^u) rescales time: the crossing is the
    deterministic hitting time from x divided by ε (exact as the noise
    vanishes, unlike a chord, which is early on a convex growth curve).
    Falls back to linear interpolation in a where ε is degenerate.
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        eps = (x_new - x) / (g * np.exp(u))
        a_c = model.a_crit if a_crit is None else a_crit
        t_det = hitting_cycles_quadrature(model, x, lc, m, u, a_c)
        t = t_det / eps
        chord = (a_c - x) / (x_new - x) * dt
    t = np.where(np.isfinite(t) & (eps > 0), t, chord)
    return np.clip(t, 0.0, dt)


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


@dataclass
class RulDistribution:
    """Weighted sample of RUL in cycles; +inf marks a censored (not failed) particle.

    ``weights`` are normalised on construction.  ``horizon_cycles`` is the
    censoring horizon the sample was produced with, if any (stochastic mode).
    """

    times: Array
    weights: Array
    horizon_cycles: float | None = None

    def __post_init__(self) -> None:
        self.times = np.asarray(self.times, dtype=float)
        self.weights = np.asarray(self.weights, dtype=float)
        if self.times.ndim != 1 or self.times.shape != self.weights.shape or self.times.size == 0:
            raise ValueError("times and weights must be non-empty 1-d arrays of equal length")
        if np.isnan(self.times).any() or (self.times < 0).any():
            raise ValueError("RUL times must be non-negative (inf for censored), not NaN")
        total = float(self.weights.sum())
        if not (math.isfinite(total) and total > 0) or (self.weights < 0).any():
            raise ValueError("weights must be non-negative with a positive finite sum")
        self.weights = self.weights / total


def series_system(
    dists: Sequence[RulDistribution], rng: np.random.Generator, n_samples: int = 10_000
) -> RulDistribution:
    """System RUL of independent components in series: the first failure (SPEC §4.3).

    Draws ``n_samples`` times from each component's weighted distribution (in
    the order given), takes the elementwise minimum and returns them with equal
    weights.  The system is censored at the smallest component horizon.
    """
    if not dists:
        raise ValueError("need at least one component RUL distribution")
    if n_samples < 1:
        raise ValueError("n_samples must be positive")
    t = np.full(int(n_samples), np.inf)
    for d in dists:
        idx = rng.choice(d.times.size, size=int(n_samples), p=d.weights)
        np.minimum(t, d.times[idx], out=t)
    horizons = [d.horizon_cycles for d in dists if d.horizon_cycles is not None]
    h = min(horizons) if horizons else None
    if h is not None:
        t[t > h] = np.inf
    return RulDistribution(t, np.full(t.size, 1.0 / t.size), h)
