"""Paris-law crack growth and the particle transition (SPEC §3).

Each particle carries a crack length ``a`` (m) and the Paris parameters
``log10 C`` and ``m``; the coupling disturbance ``u`` is a log-rate bias, shared
(a scalar) or per particle.  The growth rate is

    da/dN = C · e^u · ΔK(a)^m,

evaluated in log space, ``exp(ln10·log10C + u + m·lnΔK)``, which is cheap and
cannot overflow silently.  Between two measurements the rate is integrated
deterministically in the power-law variable Y = a^{1−m/2}
(:mod:`app.estimation.integration`): exact in one step for the infinite
plate, midpoint/RK4 sub-steps on the slowly varying shape factor for ``mt``
and ``ct`` (at most 200); the increment is then multiplied by a mean-one
log-normal factor, so the crack is unbiased, never shrinks and is capped at
the geometry's upper limit, where it counts as failed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import truncnorm

from app.estimation.arrays import Array
from app.estimation.bounds import PARAMETER_BOUNDS
from app.estimation.config import ModelConfig, NormalPrior
from app.estimation.geometry import Geometry, critical_crack_length, make_geometry
from app.estimation.integration import PowerLawRate, RateCorrection, integrate_log_crack

_LN10 = math.log(10.0)

#: The coupling disturbance u: one value shared by every particle, or one per particle.
Disturbance = float | Array


def no_disturbance(u: Disturbance) -> bool:
    """True for a scalar disturbance u = 0 (the rate is the plain Paris law)."""
    return np.ndim(u) == 0 and float(u) == 0.0


class ParisModel:
    """Paris-law degradation model of one component (SPEC §3)."""

    PARAMETER_BOUNDS = PARAMETER_BOUNDS

    def __init__(self, cfg: ModelConfig) -> None:
        if not isinstance(cfg, ModelConfig):
            raise TypeError("ParisModel needs a ModelConfig")
        joint = cfg.prior.paris is not None
        for j, (name, mean) in enumerate(zip(("log10_c", "m"), cfg.prior.paris_mean(), strict=True)):
            lo, hi = PARAMETER_BOUNDS[name]
            if not lo <= mean <= hi:
                field = f"prior.paris.mean[{j}] ({name})" if joint else f"prior.{name}.mean"
                raise ValueError(f"{field} = {mean} is outside its support [{lo}, {hi}]")
        self.cfg = cfg
        self.geometry: Geometry = make_geometry(cfg)
        self.a_crit: float = critical_crack_length(cfg, self.geometry)
        self.upper_limit_m: float = self.geometry.upper_limit_m
        self.process_noise: float = float(cfg.process_noise)
        self.reference_cycles: float = float(cfg.reference_cycles)
        self._log_upper: float = math.log(self.upper_limit_m)
        #: the model-form correction g(a) of the log rate (SPEC §6), or None
        self.correction: RateCorrection | None = RateCorrection.from_config(cfg.rate_correction)

    # ------------------------------------------------------------------ rate
    @staticmethod
    def log_rate_coefficient(log10_c: ArrayLike, u: Disturbance) -> Array:
        """ln(C·e^u) = ln10·log10C + u, the additive constant of the log rate."""
        if no_disturbance(u):  # the common case: one pass fewer
            return np.multiply(np.asarray(log10_c, dtype=float), _LN10)
        return _LN10 * np.asarray(log10_c, dtype=float) + u

    def growth_rate(self, a: ArrayLike, log10_c: ArrayLike, m: ArrayLike, u: Disturbance = 0.0) -> Array:
        """Paris law da/dN = 10^log10C · e^{u + g(a)} · ΔK(a)^m (SPEC §3, §6), broadcasting.

        ``+inf`` at or above the upper validity limit (failed); 0 where ΔK = 0.
        """
        dk = self.geometry.delta_k(a)
        with np.errstate(divide="ignore", over="ignore"):
            log_rate = self.log_rate_coefficient(log10_c, u) + np.asarray(m, dtype=float) * np.log(dk)
            if self.correction is not None:
                log_rate = log_rate + self.correction(a)
            return np.exp(log_rate)

    # ------------------------------------------------------------ integration
    def power_law_rate(self, log_coef: Array, m: Array) -> PowerLawRate:
        """Per-particle constants of the rate for :mod:`app.estimation.integration` (with g(a), if any)."""
        return PowerLawRate(self.geometry, log_coef, m, self.correction)

    def integrate_log_crack(self, log_a: Array, rate: PowerLawRate, cycles: float,
                            floor_m: float | None = None) -> Array:
        """ln a after ``cycles`` of noise-free growth (negative: backwards, floored at ``floor_m``)."""
        lower = None if floor_m is None else math.log(floor_m)
        return integrate_log_crack(self.geometry, rate, log_a, cycles, self._log_upper, lower)

    def undisturbed_rate(self, log10_c: ArrayLike, m: ArrayLike) -> PowerLawRate:
        """The rate constants :meth:`transition` uses at u = 0, for a caller that keeps them.

        They depend on the parameters only, so a filter whose (log10 C, m) did
        not change since the last step passes them back (``rate=``) instead of
        having them recomputed.
        """
        return self.power_law_rate(self.log_rate_coefficient(log10_c, 0.0), np.asarray(m, dtype=float))

    def _increment(self, a: Array, log_coef: Array | None, m: Array | None, cycles: float,
                   rate: PowerLawRate | None = None) -> tuple[Array, Array]:
        """Deterministic increment Δa_det over ``cycles`` (≥ 0, capped so a + Δa ≤ limit).

        Also returns ln a' of the deterministic path (≥ the log limit where it reached the limit).
        """
        x = np.log(a)
        if rate is None:
            if log_coef is None or m is None:
                raise ValueError("give the rate or its constants (log_coef and m)")
            rate = self.power_law_rate(log_coef, m)
        log_a_new = self.integrate_log_crack(x, rate, cycles)
        lg = np.subtract(log_a_new, x)
        np.expm1(lg, out=lg)  # Δa/a, accurate for tiny growth
        lg *= a
        head = np.subtract(self.upper_limit_m, a)
        np.maximum(head, 0.0, out=head)
        return np.fmin(lg, head, out=lg), log_a_new

    @staticmethod
    def _gap(cycles: float) -> float:
        if not (isinstance(cycles, (int, float, np.floating, np.integer)) and math.isfinite(cycles) and cycles > 0):
            raise ValueError(f"cycles must be a positive finite number, got {cycles!r}")
        return float(cycles)

    def _prepare(self, a: ArrayLike, log10_c: ArrayLike, m: ArrayLike, u: Disturbance,
                 cycles: float) -> tuple[Array, Array, Array, float]:
        cycles = self._gap(cycles)
        x = np.asarray(a, dtype=float)
        log_coef = self.log_rate_coefficient(log10_c, u)
        mm = np.asarray(m, dtype=float)
        if log_coef.shape != x.shape or mm.shape != x.shape:
            x, log_coef, mm = (np.ascontiguousarray(v) for v in np.broadcast_arrays(x, log_coef, mm))
        return x, log_coef, mm, float(cycles)

    def deterministic_growth(
        self, a: ArrayLike, log10_c: ArrayLike, m: ArrayLike, u: Disturbance, cycles: float
    ) -> Array:
        """Crack length after ``cycles`` of noise-free Paris growth (SPEC §3), capped at the limit."""
        x, log_coef, mm, cycles = self._prepare(a, log10_c, m, u, cycles)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            inc, log_a_new = self._increment(x, log_coef, mm, cycles)
            inc += x
            np.minimum(inc, self.upper_limit_m, out=inc)
            inc[log_a_new >= self._log_upper] = self.upper_limit_m
            return inc

    def noise_scale(self, cycles: float) -> float:
        """s = σ_w·√(ΔN/ΔN_ref), the log-sd of the increment factor (SPEC §3)."""
        return self.process_noise * math.sqrt(cycles / self.reference_cycles)

    def transition(
        self,
        a: ArrayLike,
        log10_c: ArrayLike,
        m: ArrayLike,
        u: Disturbance,
        cycles: float,
        rng: np.random.Generator,
        rate: PowerLawRate | None = None,
    ) -> tuple[Array, Array]:
        """Propagate particles over a gap of ``cycles`` (SPEC §3); returns ``(a_new, g)``.

        ``rate``: :meth:`undisturbed_rate` of these same (log10 C, m), kept by
        the caller from an earlier step; only with u = 0 (the result is identical).

        The rate is integrated once, with ``u`` (:mod:`app.estimation.integration`);
        the increment Δa_det is then multiplied by ε ~ LogNormal(−s²/2, s²).
        ``g = Δa_det·e^{−u}`` is the u-free increment that recursive EM needs
        (SPEC §4.1): exact to first order in the growth over the gap (exact for
        a constant rate), and it makes r = ln(Δa/g) = u + ln ε exactly, so EM
        sees the disturbance without a second integration.  ``g = 0`` for
        particles already at the limit; EM should skip them.  ε is drawn only
        when s > 0 (one standard normal per particle), so the random stream is
        reproducible.
        """
        log_coef: Array | None
        mm: Array | None
        if rate is None:
            x, log_coef, mm, cycles = self._prepare(a, log10_c, m, u, cycles)
        elif no_disturbance(u):
            x, log_coef, mm, cycles = np.asarray(a, dtype=float), None, None, self._gap(cycles)
            if rate.k.shape != x.shape:
                raise ValueError("the kept rate is for another number of particles")
        else:
            raise ValueError("a kept rate is for u = 0 only")
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator")
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            g, _ = self._increment(x, log_coef, mm, cycles, rate)
            s = self.noise_scale(cycles)
            if s > 0.0:
                inc = rng.standard_normal(x.shape)
                inc *= s
                inc -= 0.5 * s * s
                np.exp(inc, out=inc)
                inc *= g
            else:
                inc = g.copy()
            if not no_disturbance(u):
                g *= math.exp(-u) if np.ndim(u) == 0 else np.exp(-np.asarray(u, dtype=float))
            inc += x
            return np.minimum(inc, self.upper_limit_m, out=inc), g

    # -------------------------------------------------------------- particles
    def initial_particles(self, n: int, rng: np.random.Generator) -> dict[str, Array]:
        """Draw ``n`` particles from the priors (SPEC §3).

        Normal priors, each truncated (not clipped) to its support: the crack to
        a > 0 (then capped at the upper limit), log10 C and m to
        :data:`PARAMETER_BOUNDS`.  ``sd = 0`` gives a constant array and draws
        nothing.  Draw order: a, log10_c, m; a joint ``paris`` prior draws the
        pair together (:func:`joint_normal_in_bounds`) after a.
        """
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator")
        a = self.draw_cracks(self.cfg.prior.crack_m, int(n), rng)
        log10_c, m = self.draw_parameters(int(n), rng)
        return {"a": a, "log10_c": log10_c, "m": m}

    def draw_cracks(self, prior: NormalPrior, n: int, rng: np.random.Generator) -> Array:
        """``n`` cracks (m) from a normal ``prior`` truncated to a > 0, capped at the upper limit (SPEC §3, §8.2)."""
        return np.minimum(_truncated_normal(prior, 0.0, math.inf, n, rng), self.upper_limit_m)

    def draw_parameters(self, n: int, rng: np.random.Generator) -> tuple[Array, Array]:
        """``n`` draws of (log10 C, m) from the prior, joint or independent, within their bounds (SPEC §3)."""
        p = self.cfg.prior
        if p.paris is not None:
            return joint_normal_in_bounds(p.paris_mean(), p.paris_cov(), n, rng)
        log10_c_prior, m_prior = p.independent()
        return (_truncated_normal(log10_c_prior, *PARAMETER_BOUNDS["log10_c"], n, rng),
                _truncated_normal(m_prior, *PARAMETER_BOUNDS["m"], n, rng))

    def margin(self, a: ArrayLike) -> Array:
        """Margin a_crit − a (SPEC §3); ≤ 0 once failed."""
        return self.a_crit - np.asarray(a, dtype=float)

    def failed(self, a: ArrayLike) -> NDArray[np.bool_]:
        """True where a ≥ a_crit (SPEC §3)."""
        return np.asarray(a, dtype=float) >= self.a_crit


#: Redraw rounds of :func:`joint_normal_in_bounds` before the few left outside are clipped.
JOINT_REDRAW_ROUNDS = 20


def joint_normal_in_bounds(mean: Sequence[float], cov: Sequence[Sequence[float]], n: int,
                           rng: np.random.Generator) -> tuple[Array, Array]:
    """``n`` draws of (log10 C, m) ~ N(mean, cov) truncated to :data:`PARAMETER_BOUNDS` (SPEC §3).

    One ``standard_normal((n, 2))`` call through the Cholesky factor; draws outside
    the support are drawn again (whole rows, vectorised) up to
    :data:`JOINT_REDRAW_ROUNDS` times, which is truncation, not clipping; a
    prior so far outside that draws still fall out is clipped.
    """
    mu = np.asarray(mean, dtype=float)
    factor = np.linalg.cholesky(np.asarray(cov, dtype=float))
    bounds = np.array([PARAMETER_BOUNDS["log10_c"], PARAMETER_BOUNDS["m"]])
    theta = mu + rng.standard_normal((n, 2)) @ factor.T
    for _ in range(JOINT_REDRAW_ROUNDS):
        out = np.flatnonzero(((theta < bounds[:, 0]) | (theta > bounds[:, 1])).any(axis=1))
        if out.size == 0:
            break
        theta[out] = mu + rng.standard_normal((out.size, 2)) @ factor.T
    theta = np.clip(theta, bounds[:, 0], bounds[:, 1])
    return np.ascontiguousarray(theta[:, 0]), np.ascontiguousarray(theta[:, 1])


def _truncated_normal(prior: NormalPrior, lo: float, hi: float, n: int, rng: np.random.Generator) -> Array:
    """Draws from N(mean, sd²) truncated to (lo, hi); a constant array when sd = 0."""
    if prior.sd == 0.0:
        return np.full(n, float(prior.mean))
    lo_std, hi_std = (lo - prior.mean) / prior.sd, (hi - prior.mean) / prior.sd
    return truncnorm.rvs(lo_std, hi_std, loc=prior.mean, scale=prior.sd, size=n, random_state=rng)
