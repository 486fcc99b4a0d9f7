"""Maximum marginal likelihood of the fleet's noise levels on the members' log growth rates (SPEC §6).

Between two kept readings of a member, the secant log rate
e_k = ln(Δy_k/ΔN_k) + s_k²/2 is, under the filters' own model (SPEC §3, §6),

    e_k = ln10·log10C_i + m_i·lnΔK(ā_k) + u(t_k) + ln ε_k + (v_{k+1} − v_k)/Δy_k,

linearised in the measurement errors v (sd σ_v), with ā_k and t_k the interval's
mid crack and mid cycle, u an Ornstein–Uhlenbeck disturbance (stationary sd τ,
memory M = 1/κ), ln ε_k the increment noise, sd s_k = σ_w·√(ΔN_k/ΔN_ref).  So
each member's vector e is Gaussian with mean X·θ_i (X = [ln 10, lnΔK(ā)]) and
covariance

    C = τ²·exp(−|t_k − t_l|/M) + diag(s_k²) + σ_v²·B·Bᵀ,

B the differencing of the readings divided by Δy (a tridiagonal B·Bᵀ: the two
intervals that share a reading have negatively correlated errors, which is
what tells measurement noise from process noise).  With θ_i a fixed effect per
member, the restricted (REML) log-likelihood

    ℓ = −½ Σ_i [ln|C_i| + ln|X_iᵀC_i⁻¹X_i| + r_iᵀC_i⁻¹r_i],   r_i = e_i − X_i·θ̂_i,

summed over the fleet is maximised over (τ, M, σ_w, σ_v) — one shared set —
and gives, at the optimum, each member's generalised-least-squares θ̂_i and
its covariance (X_iᵀC_i⁻¹X_i)⁻¹, which accounts for the smooth, correlated
deviations a plain least-squares fit ignores.  Readings are merged until a
kept interval grows by at least ten pre-estimated measurement sds, so the log
of a noisy increment is nearly unbiased, and at most :data:`MAX_INTERVALS`
intervals per member are kept (cost: a Cholesky of that size per member).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.optimize import minimize

from app.estimation.arrays import Array
from app.estimation.geometry import Geometry

_LN10 = math.log(10.0)
#: A kept interval grows by at least this many pre-estimated measurement sds.
MIN_GROWTH_SDS = 10.0
#: At most this many intervals per member enter the likelihood.
MAX_INTERVALS = 80
REFERENCE_CYCLES = 1000.0
#: Search box of the noise levels (τ, memory as a multiple of the median span, σ_w, σ_v factor).
TAU_BOUNDS = (1e-3, 1.0)
MEMORY_SPAN_BOUNDS = (1e-3, 1.0)
SIGMA_W_BOUNDS = (1e-4, 1.0)
SIGMA_V_FACTOR_BOUNDS = (1e-2, 10.0)


@dataclass(frozen=True)
class RateSeries:
    """One member's secant log rates, their design and the pieces of their covariance."""

    key: str
    e: Array           # ln(Δy/ΔN), before the s²/2 correction
    x: Array           # K × 2 design [ln 10, lnΔK(ā)]
    t: Array           # mid cycles
    gaps: Array        # ΔN
    bbt: Array         # B·Bᵀ (K × K)
    a_mid: Array | None = None  # mid cracks ā (m), where a rate correction g is evaluated


def rate_series(key: str, geometry: Geometry, cycles: Array, values: Array, sigma_v0: float) -> RateSeries:
    """Kept intervals of one member (module docstring); ValueError if fewer than 3 remain."""
    keep = [0]
    step = MIN_GROWTH_SDS * sigma_v0
    for j in range(1, cycles.size):
        if values[j] - values[keep[-1]] >= step and values[j] < geometry.upper_limit_m:
            keep.append(j)
    idx = np.asarray(keep)
    if idx.size > MAX_INTERVALS + 1:  # thin evenly, keeping the first and last reading
        idx = idx[np.unique(np.round(np.linspace(0, idx.size - 1, MAX_INTERVALS + 1)).astype(int))]
    c, y = cycles[idx], values[idx]
    if c.size < 4:
        raise ValueError("too little growth between readings for the noise likelihood")
    dy, dn = np.diff(y), np.diff(c)
    a_mid = 0.5 * (y[1:] + y[:-1])
    log_dk = geometry.log_delta_k_from_log_a(np.log(a_mid))
    x = np.column_stack((np.full(dy.size, _LN10), log_dk))
    k = dy.size
    bbt = np.diag(2.0 / dy**2)
    off = -1.0 / (dy[:-1] * dy[1:])
    bbt[np.arange(k - 1), np.arange(1, k)] = off
    bbt[np.arange(1, k), np.arange(k - 1)] = off
    return RateSeries(key, np.log(dy / dn), x, 0.5 * (c[1:] + c[:-1]), dn, bbt, a_mid)


def _covariance(s: RateSeries, tau: float, memory: float, sigma_w: float, sigma_v: float) -> tuple[Array, Array]:
    """(C, s²) of one member's series."""
    s2 = sigma_w**2 * s.gaps / REFERENCE_CYCLES
    cov = sigma_v**2 * s.bbt
    if tau > 0.0:
        cov += tau**2 * np.exp(-np.abs(s.t[:, None] - s.t[None, :]) / memory)
    cov[np.diag_indices_from(cov)] += s2
    return cov, s2


def member_gls(s: RateSeries, tau: float, memory: float, sigma_w: float, sigma_v: float
               ) -> tuple[float, Array, Array]:
    """(REML term, θ̂ = (log10 C, m), Cov θ̂) of one member under the given noise levels."""
    cov, s2 = _covariance(s, tau, memory, sigma_w, sigma_v)
    factor = cho_factor(cov, lower=True, check_finite=False)
    # E ln(Δa + ε) ≈ ln Δa − Var ε/(2Δa²), Var ε = 2σ_v²: the second-order bias of a noisy increment
    e = s.e + 0.5 * s2 + sigma_v**2 * s.bbt.diagonal() / 2.0
    ci_x = cho_solve(factor, s.x, check_finite=False)
    info = s.x.T @ ci_x
    theta = np.linalg.solve(info, ci_x.T @ e)
    r = e - s.x @ theta
    quad = float(r @ cho_solve(factor, r, check_finite=False))
    logdet = 2.0 * float(np.log(np.diag(factor[0])).sum())
    _, logdet_info = np.linalg.slogdet(info)
    return 0.5 * (logdet + logdet_info + quad), theta, np.linalg.inv(info)


@dataclass(frozen=True)
class NoiseFit:
    """The fleet's noise levels and each member's GLS Paris constants under them."""

    tau: float
    memory_cycles: float
    process_noise: float
    measurement_noise_m: float
    thetas: Array
    covs: Array
    keys: list[str]
    neg_log_likelihood: float
    converged: bool


def fit_noise_levels(series: Sequence[RateSeries], sigma_v0: float, span: float,
                     with_disturbance: bool = True, fixed_sigma_v: float | None = None) -> NoiseFit:
    """Maximise the fleet's summed REML log-likelihood over (τ, M, σ_w, σ_v) (module docstring).

    Optimised in logs inside a box (bounded L-BFGS-B, numerical gradients), started
    at τ = 0.1, M = span/8, σ_w = 0.05 and σ_v at its difference-based estimate
    ``sigma_v0``.  ``with_disturbance=False`` fixes τ = 0; σ_v is then held at
    ``fixed_sigma_v`` when given (a property of the measurements, not of the growth
    model) and σ_w alone is fitted: the level a filter without a disturbance needs,
    which must carry the fleet's persistent variability in its increment noise
    instead.  Without ``fixed_sigma_v`` both σ_w and σ_v are fitted, the nested model
    the disturbance is tested against (:func:`disturbance_supported`).
    """
    if not series:
        raise ValueError("no member has enough growth for the noise likelihood")
    lo = np.log([TAU_BOUNDS[0], MEMORY_SPAN_BOUNDS[0] * span, SIGMA_W_BOUNDS[0], SIGMA_V_FACTOR_BOUNDS[0] * sigma_v0])
    hi = np.log([TAU_BOUNDS[1], MEMORY_SPAN_BOUNDS[1] * span, SIGMA_W_BOUNDS[1], SIGMA_V_FACTOR_BOUNDS[1] * sigma_v0])
    z0 = np.clip(np.log([0.1, span / 8.0, 0.05, sigma_v0 if fixed_sigma_v is None else fixed_sigma_v]), lo, hi)
    free = np.array([with_disturbance, with_disturbance, True, fixed_sigma_v is None])

    def levels(z_free: Array) -> tuple[float, float, float, float]:
        z = z0.copy()
        z[free] = z_free
        tau, mem, sw, sv = (float(v) for v in np.exp(z))
        return (tau if with_disturbance else 0.0), mem, sw, sv

    def objective(z_free: Array) -> float:
        try:
            return sum(member_gls(s, *levels(z_free))[0] for s in series)
        except (np.linalg.LinAlgError, ValueError):
            return 1e300

    res = minimize(objective, z0[free], method="L-BFGS-B", bounds=list(zip(lo[free], hi[free], strict=True)),
                   options={"maxiter": 200, "eps": 1e-4})
    z_best = res.x if np.all(np.isfinite(res.x)) else z0[free]
    tau, mem, sw, sv = levels(z_best)
    parts = [member_gls(s, tau, mem, sw, sv) for s in series]
    return NoiseFit(tau, mem, sw, sv, np.array([p[1] for p in parts]), np.array([p[2] for p in parts]),
                    [s.key for s in series], float(res.fun), bool(res.success))


#: Free parameters the OU disturbance adds to the noise model: its stationary sd τ and memory M.
DISTURBANCE_PARAMETERS = 2


def disturbance_supported(with_u: NoiseFit, without_u: NoiseFit) -> bool:
    """Whether the fleet's readings support an OU disturbance (Akaike's criterion, SPEC §6).

    ``with_u`` is the full fit and ``without_u`` the nested one with τ = 0 and σ_v
    free.  The disturbance is kept when it raises the restricted log-likelihood by
    more than its :data:`DISTURBANCE_PARAMETERS` parameters, i.e. when it lowers the
    AIC.  A fleet of short records (a dozen readings per member) cannot tell a
    disturbance's memory from the members' own constants; its fit then puts the
    memory at the search bound with a gain of about one log-likelihood unit, and a
    member given that disturbance gets intervals wider than its data warrant.
    """
    gain = without_u.neg_log_likelihood - with_u.neg_log_likelihood
    return bool(gain > DISTURBANCE_PARAMETERS)
