"""Hitting times under a future duty (SPEC §7.4, with §7.2's spectra and toughness).

Quadrature (:func:`hitting_cycles_under_duty`).  With G_i the reference-load
cycles from particle i's crack a_i (SPEC §7.1), a block of n cycles consumes
n·r_i reference cycles, r_i = Σ_j s_j (L_j/L_ref)^{m_i}
(:func:`~app.estimation.duty.equivalent_load_factor`).  After blocks that
consumed K_i reference cycles the crack is G_i^{-1}(K_i), so the reference
cycles left to a block's critical crack c are G_i(c) − K_i, where G_i(c) is the
§4.3 quadrature from a_i to c: no crack is integrated forward, and a critical
crack that changes from block to block costs, per further distinct value, the
cycles between it and the first (ΔK at 16 points common to all particles).  A
particle fails inside the first block where that remainder is at most n·r_i,
after remainder/r_i of its cycles; an open-ended last block takes the rest.  A
finite duty that ends before the particle fails leaves it censored (+inf), as
does a rate that vanishes.

Critical crack per block (:func:`block_critical_crack`): a ``critical_crack_m``
given at creation (or an ``a_crit`` asked for) holds under every load.  With a
fracture toughness, K_max = L·f(a)/(1−R) ≥ K_IC with the creation stress ratio,
judged at the block's largest load (under a spectrum the smallest of its loads'
critical cracks); a crack already beyond the next block's critical crack fails
when that block starts, and a load above what even a vanishing crack carries
fails every particle at its start.

Stochastic (:func:`hitting_cycles_stochastic_under_duty`): the §4.3 Monte-Carlo
simulation, its steps cut at the block boundaries, each block's load entering
the transition as the log-rate shift ln r_i with the noise on the real cycles
(:mod:`app.estimation.load_history`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.estimation.arrays import Array
from app.estimation.duty import Duty, DutyBlock, equivalent_load_factor, reference_load
from app.estimation.geometry import GeometrySpec, LoadSpec, critical_crack_length
from app.estimation.paris import Disturbance, ParisModel
from app.estimation.rul.forecast import DisturbanceForecast, advance_disturbance
from app.estimation.rul.hitting import crossing_time, cycles_between_cracks, hitting_cycles_quadrature, step_length


@dataclass(frozen=True)
class _ToughnessAtLoad:
    """The failure criterion of a model under another load, for :func:`critical_crack_length`.

    K_max = (L/L_ref)·ΔK_ref(a)/(1−R) ≥ K_IC is ΔK_ref(a)/(1−R) ≥ K_IC·L_ref/L: the creation
    geometry with the toughness divided by the load ratio.
    """

    geometry: GeometrySpec
    load: LoadSpec
    fracture_toughness_mpa_sqrt_m: float
    stress_ratio: float
    critical_crack_m: None = None


def critical_crack_under_load(model: ParisModel, load_ratio: float) -> float:
    """The critical crack at ``load_ratio`` = L/L_ref times the creation load (SPEC §7.2).

    The model's a_crit when it was given (``critical_crack_m``) or at the creation load;
    otherwise the root of K_max(a; L) = K_IC, capped at the geometry limit; 0 when even a
    vanishing crack exceeds K_IC under that load (every crack fails on loading).
    """
    if not (math.isfinite(load_ratio) and load_ratio > 0.0):
        raise ValueError(f"load_ratio must be a positive finite number, got {load_ratio!r}")
    cfg = model.cfg
    toughness = cfg.fracture_toughness_mpa_sqrt_m
    if cfg.critical_crack_m is not None or toughness is None or load_ratio == 1.0:
        return model.a_crit
    spec = _ToughnessAtLoad(cfg.geometry, cfg.load, toughness / load_ratio, cfg.stress_ratio)
    try:
        return critical_crack_length(spec, model.geometry)
    except ValueError:  # K_max ≥ K_IC even for a vanishing crack
        return 0.0


def block_critical_crack(model: ParisModel, block: DutyBlock, load_ref: float, a_crit: float | None = None) -> float:
    """The critical crack under ``block``: ``a_crit`` if given (capped at the geometry limit), else at the
    block's largest load (SPEC §7.2)."""
    if a_crit is not None:
        if isinstance(a_crit, bool) or not (math.isfinite(a_crit) and a_crit > 0):
            raise ValueError(f"a_crit must be a positive length, got {a_crit!r}")
        return min(float(a_crit), model.upper_limit_m)
    return critical_crack_under_load(model, block.max_load / load_ref)


class _CriticalCracks:
    """:func:`block_critical_crack` of each block, solved once per largest load (a duty repeats its loads)."""

    def __init__(self, model: ParisModel, load_ref: float, a_crit: float | None) -> None:
        self.model, self.load_ref, self.a_crit = model, load_ref, a_crit
        self.known: dict[float, float] = {}

    def of(self, block: DutyBlock) -> float:
        top = block.max_load
        if top not in self.known:
            self.known[top] = block_critical_crack(self.model, block, self.load_ref, self.a_crit)
        return self.known[top]


def _particles(a: ArrayLike, log10_c: ArrayLike, m: ArrayLike) -> tuple[Array, Array, Array]:
    x, lc, mm = (np.ascontiguousarray(v, dtype=float) for v in np.broadcast_arrays(
        np.asarray(a, dtype=float), np.asarray(log10_c, dtype=float), np.asarray(m, dtype=float)))
    if x.ndim != 1:
        raise ValueError("particles must be 1-d arrays")
    return x, lc, mm


def _check_duty(duty: Duty) -> None:
    if not isinstance(duty, Duty):
        raise TypeError(f"duty must be a Duty, got {type(duty).__name__}")


class _ReferenceCyclesToCrack:
    """G_i(c) − G_i(a_i), the reference-load cycles from each particle's crack to a crack c (§4.3 quadrature).

    Computed for a crack when a block first needs it, and only for the particles still alive
    then; kept for the later blocks with the same critical crack.  The first crack is the
    quadrature from each particle's crack; a later one is the first's plus or minus the cycles
    between the two cracks (:func:`~app.estimation.rul.hitting.cycles_between_cracks`, the same rule on a
    span common to all particles, so ΔK is taken at 16 points instead of 16 per particle).
    """

    def __init__(self, model: ParisModel, a: Array, log10_c: Array, m: Array, u: Disturbance) -> None:
        self.model, self.a, self.log10_c, self.m = model, a, log10_c, m
        self.u = u
        self.u_per_particle = None if np.ndim(u) == 0 else np.broadcast_to(np.asarray(u, dtype=float), a.shape)
        self.known: dict[float, Array] = {}
        #: the first crack computed for the whole cloud, and its cycles: what later cracks start from
        self.base: tuple[float, Array] | None = None

    def of(self, crack: float, live: NDArray[np.intp]) -> Array:
        """The cycles to ``crack`` of the particles ``live`` (0 for a crack of 0: failed on loading)."""
        if crack <= 0.0:
            return np.zeros(live.size)
        n = self.a.size
        if crack not in self.known:
            if live.size == n:  # the whole cloud: the quadrature of the arrays as given
                self.known[crack] = hitting_cycles_quadrature(self.model, self.a, self.log10_c, self.m, self.u, crack)
                if self.base is None:
                    self.base = crack, self.known[crack]
                return self.known[crack]
            self.known[crack] = np.full(n, np.nan)
        full = self.known[crack]
        out = full if live.size == n else full[live]
        missing = np.isnan(out)
        if missing.any():
            full[live[missing]] = self._compute(crack, live[missing])
            out = full if live.size == n else full[live]
        return out

    def _u(self, who: NDArray[np.intp]) -> Disturbance:
        return self.u if self.u_per_particle is None else self.u_per_particle[who]

    def _compute(self, crack: float, who: NDArray[np.intp]) -> Array:
        """G(crack) for the particles ``who``: from the first crack computed (for the whole cloud)
        plus or minus the cycles between the two cracks, for the particles below both; the
        quadrature from their own crack for the others."""
        model = self.model
        if self.base is None:
            return hitting_cycles_quadrature(model, self.a[who], self.log10_c[who], self.m[who], self._u(who), crack)
        base_crack, base = self.base
        out = np.empty(who.size)
        below = self.a[who] <= min(crack, base_crack)
        near, far = who[below], who[~below]
        if near.size:
            lo, hi = sorted((crack, base_crack))
            piece = cycles_between_cracks(model, lo, hi, self.log10_c[near], self.m[near], self._u(near))
            out[below] = np.maximum(base[near] + piece if crack > base_crack else base[near] - piece, 0.0)
        if far.size:
            out[~below] = hitting_cycles_quadrature(model, self.a[far], self.log10_c[far], self.m[far], self._u(far),
                                                    crack)
        return out


def hitting_cycles_under_duty(model: ParisModel, a: ArrayLike, log10_c: ArrayLike, m: ArrayLike, u: Disturbance,
                              duty: Duty, a_crit: float | None = None) -> Array:
    """Deterministic hitting time per particle under ``duty``, in cycles from now (SPEC §7.4 quadrature).

    Block by block with the §4.3 quadrature at the creation load (module docstring); ``u`` is
    held.  0 for a particle already at its first block's critical crack; +inf for one the duty
    does not fail before its end (a finite last block: censored) or whose rate vanishes.  A
    one-block open-ended duty at the creation load gives :func:`hitting_cycles_quadrature`'s
    answer exactly.  ``a_crit`` (e.g. another crack length asked for) holds under every load.
    Cost: one quadrature (one with ``critical_crack_m``), the cycles between two cracks for each
    further distinct critical crack, over the particles alive when a block first meets it, and a
    few array operations per block.
    """
    _check_duty(duty)
    load_ref = reference_load(model, duty.kind)
    x, lc, mm = _particles(a, log10_c, m)
    to_crack = _ReferenceCyclesToCrack(model, x, lc, mm, u)
    cracks = _CriticalCracks(model, load_ref, a_crit)
    factors: dict[tuple[tuple[float, float], ...], Array] = {}
    times = np.full(x.shape, np.inf)
    live = np.arange(x.size)  # particles not failed yet, and the reference cycles they consumed
    consumed = np.zeros(x.shape)
    start = 0.0
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for block in duty.blocks:
            crack = cracks.of(block)
            key = block.shares_and_loads
            if key not in factors:
                factors[key] = np.broadcast_to(equivalent_load_factor(block, mm, load_ref), x.shape)
            target, rate = to_crack.of(crack, live), factors[key]
            if live.size < x.size:
                rate = rate[live]
            remaining = np.maximum(target - consumed, 0.0)
            fail = remaining < np.inf
            if block.cycles is not None:
                need = block.cycles * rate
                fail &= remaining <= need
            spent = np.where(remaining[fail] > 0.0, remaining[fail] / rate[fail], 0.0)
            times[live[fail]] = start + spent
            if block.cycles is None:
                break
            keep = ~fail
            live, consumed = live[keep], consumed[keep] + need[keep]
            if not live.size:
                break
            start += block.cycles
    return times


def hitting_cycles_stochastic_under_duty(
    model: ParisModel,
    a: ArrayLike,
    log10_c: ArrayLike,
    m: ArrayLike,
    u: Disturbance | DisturbanceForecast,
    duty: Duty,
    rng: np.random.Generator,
    horizon_cycles: float,
    step_cycles: float | None = None,
    a_crit: float | None = None,
) -> Array:
    """Monte-Carlo hitting time under ``duty`` with the process noise (SPEC §7.4 stochastic mode).

    As :func:`~app.estimation.rul.hitting.hitting_cycles_stochastic` (the disturbance's own dynamics
    too), censored at the horizon or at the end of a finite duty, whichever is first.  Each
    block runs in equal steps of at most the step length (default ΔN_ref, enlarged as there so
    that the horizon takes at most MAX_STOCHASTIC_STEPS), so a block boundary is always a step
    boundary and the duty adds at most one step per block.  A block's load enters
    :meth:`ParisModel.transition` as u + ln r_i on the real cycles (noise scale in real cycles);
    a crack at or beyond a block's critical crack when it starts fails at its start.
    """
    _check_duty(duty)
    step = step_length(model, horizon_cycles, step_cycles)
    end = min(float(horizon_cycles), duty.total_cycles)
    load_ref = reference_load(model, duty.kind)
    fc = u if isinstance(u, DisturbanceForecast) else DisturbanceForecast(level=u)
    moving = fc.memory_cycles is not None or fc.walk_scale > 0.0
    dev0 = fc.deviation if fc.memory_cycles is not None else 0.0
    x0, lc0, mm0 = _particles(a, log10_c, m)
    level, dev = (np.array(np.broadcast_to(np.asarray(v, dtype=float), x0.shape)) for v in (fc.held(), dev0))
    times = np.full(x0.shape, np.inf)
    alive = np.arange(x0.size)
    cracks = _CriticalCracks(model, load_ref, a_crit)
    x, lc, mm, lv, dv = x0.copy(), lc0, mm0, level, dev
    block_start = 0.0
    for block in duty.blocks:
        if not alive.size or block_start >= end:
            break
        crack = cracks.of(block)
        at_start = x >= crack
        if at_start.any():
            times[alive[at_start]] = block_start
            keep = ~at_start
            alive, x, lc, mm, lv, dv = alive[keep], x[keep], lc[keep], mm[keep], lv[keep], dv[keep]
        block_end = _block_end(block, block_start, end)
        steps = _block_steps(block_start, block_end, step)
        dt = (block_end - block_start) / steps
        with np.errstate(divide="ignore", over="ignore"):
            shift = np.log(equivalent_load_factor(block, mm, load_ref))
        for j in range(steps):
            if not alive.size:
                break
            now = block_start + j * dt
            uu = (lv + dv if moving else lv) + shift
            x_new, g = model.transition(x, lc, mm, uu, dt, rng)
            hit = x_new >= crack
            if hit.any():
                times[alive[hit]] = now + crossing_time(model, x[hit], x_new[hit], g[hit], lc[hit], mm[hit], uu[hit],
                                                        dt, crack)
                keep = ~hit
                alive, x_new, lc, mm, lv, dv, shift = (alive[keep], x_new[keep], lc[keep], mm[keep], lv[keep],
                                                       dv[keep], shift[keep])
            if moving and alive.size:
                lv, dv = advance_disturbance(fc, lv, dv, dt, model.reference_cycles, rng)
            x = x_new
        block_start = block_end
    return times


def _block_end(block: DutyBlock, block_start: float, end: float) -> float:
    return end if block.cycles is None else min(block_start + block.cycles, end)


def _block_steps(block_start: float, block_end: float, step: float) -> int:
    """Equal steps of at most ``step`` over a block (a relative 1e-12 spared, so round-off adds none)."""
    return max(1, math.ceil((block_end - block_start) / step * (1.0 - 1e-12)))


def stochastic_steps_under_duty(model: ParisModel, duty: Duty, horizon_cycles: float,
                                step_cycles: float | None = None) -> int:
    """Steps :func:`hitting_cycles_stochastic_under_duty` takes at most (while particles are alive):
    at most MAX_STOCHASTIC_STEPS and one more per block, the bound a service puts on its work
    (× max(N, STEP_COST_PARTICLES), as :func:`~app.estimation.rul.hitting.stochastic_work`)."""
    _check_duty(duty)
    step = step_length(model, horizon_cycles, step_cycles)
    end = min(float(horizon_cycles), duty.total_cycles)
    total, block_start = 0, 0.0
    for block in duty.blocks:
        if block_start >= end:
            break
        block_end = _block_end(block, block_start, end)
        total += _block_steps(block_start, block_end, step)
        block_start = block_end
    return total
