"""Hitting times: remaining useful life from the weighted particles (SPEC §4.3).

The RUL of a particle is the number of cycles until its crack reaches a_crit.
The fast path integrates the Paris law backwards in closed form,
T_i = ∫_{a_i}^{a_crit} da / (C_i e^u ΔK(a)^{m_i}), by Gauss–Legendre quadrature
in the variable x = ln a (the integrand is smooth and close to exponential
there), vectorised as an N × nodes array.  The stochastic path simulates the
increment noise forward with the filter's own transition.  A method's
disturbance is carried forward by its
:class:`~app.estimation.rul.forecast.DisturbanceForecast`: a level held, a deviation that
reverts with its memory (:func:`~app.estimation.rul.forecast.reverting_time_change` in the
quadrature) and, for a disturbance in cycles, its future fluctuation
(:func:`~app.estimation.rul.forecast.spread_by_disturbance`; simulated in the stochastic path).  Either way
the result is a weighted sample of hitting times, +inf where the crack never
reaches a_crit (within the horizon; :class:`~app.estimation.rul.distribution.RulDistribution`),
summarised by :func:`app.estimation.rul.summary.summarise_rul`; docs/rul.md states the
censoring semantics.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.polynomial.legendre import leggauss
from numpy.typing import ArrayLike

from app.estimation.arrays import Array
from app.estimation.integration import MIN_CRACK_M, RateCorrection
from app.estimation.paris import Disturbance, ParisModel
from app.estimation.rul.forecast import DisturbanceForecast, advance_disturbance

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
