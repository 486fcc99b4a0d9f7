"""``resample_move``: static parameters, rejuvenated by a Metropolis–Hastings move after resampling (SPEC §4).

No Liu–West kernel (the parameters are static); after each resampling one random-walk
Metropolis–Hastings move per particle on (log10 C, m) that leaves p(θ | crack path)
invariant (see :class:`ResampleMove`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from app.estimation.arrays import Array
from app.estimation.filter import PARAMETERS, ParticleCloud
from app.estimation.liu_west import cholesky_2x2
from app.estimation.methods.base import Method
from app.estimation.paris import PARAMETER_BOUNDS

_LN10 = math.log(10.0)


class ResampleMove(Method):
    """``resample_move``: static parameters rejuvenated by one RW-MH move after resampling.

    Target of the move: p(θ | crack path) ∝ prior(θ)·Π_k p(a_k | a_{k−1}, θ),
    with the log-normal transition linearised at each step's midpoint crack ā_k:
    ln Δa_k ~ N(ln10·log10C + m·lnΔK(ā_k) + g(ā_k) + ln ΔN_k − s_k²/2, s_k²)
    (g the model's rate correction, 0 without one).  That is a
    Gaussian in θ whose sufficient statistics (S = Σ x xᵀ/s², b = Σ x y/s²,
    x = (ln 10, lnΔK(ā)), y = ln Δa − ln ΔN + s²/2) are accumulated per particle
    and resampled with it.  Moving θ given the path leaves the joint posterior
    of (path, θ) invariant, since the measurements depend on θ only through
    the path.  The proposal is θ' = θ + (2.38/√d)·L·z with L·Lᵀ the
    conditional covariance (S + prior precision)⁻¹ (depends on the path only,
    hence symmetric); moves outside PARAMETER_BOUNDS are rejected.
    """

    name = "resample_move"
    use_kernel = False

    def __init__(self, cloud: ParticleCloud, disturbance_scale: float) -> None:
        super().__init__(cloud, disturbance_scale)
        cloud.extras["rm"] = np.zeros((cloud.n, 5))
        prior = cloud.model.cfg.prior
        self.mu0 = np.array(prior.paris_mean())
        self.free = np.array(prior.paris_free())
        cov = np.array(prior.paris_cov())
        #: prior precision: diagonal (a fixed parameter has none), or the inverse of a joint block
        self.prec01 = 0.0
        if prior.paris is not None:
            prec = np.linalg.inv(cov)
            self.prec0, self.prec01 = np.array([prec[0, 0], prec[1, 1]]), float(prec[0, 1])
        else:
            var0 = np.diag(cov)
            self.prec0 = np.where(self.free, 1.0 / np.where(self.free, var0, 1.0), 0.0)

    def after_update(
        self, w: Array, a_prev: Array, g: Array, u: Array | float, gap: float, moved: NDArray[np.intp],
        w_prior: Array | None = None,
    ) -> None:
        c = self.cloud
        s = c.model.noise_scale(gap)
        if not s > 0:
            return
        inc = c.a - a_prev
        ok = (inc > 0) & (c.a < c.model.upper_limit_m)
        if not ok.any():
            return
        x1 = c.model.geometry.log_delta_k_clipped(0.5 * (a_prev[ok] + c.a[ok]))
        if self.log_load is not None:  # ln ΔK at the declared load: ln φ_i/m_i, exact for one load over the gap
            x1 = x1 + self.log_load[ok] / c.m[ok]
        y = np.log(inc[ok]) - math.log(gap) + 0.5 * s * s
        if c.model.correction is not None:  # the model-form correction g(ā) is part of the mean, not of θ
            y -= c.model.correction(0.5 * (a_prev[ok] + c.a[ok]))
        k = 1.0 / (s * s)
        st = c.extras["rm"]
        st[ok, 0] += k * _LN10 * _LN10
        st[ok, 1] += k * _LN10 * x1
        st[ok, 2] += k * x1 * x1
        st[ok, 3] += k * _LN10 * y
        st[ok, 4] += k * x1 * y

    def _log_target(self, th0: Array, th1: Array) -> Array:
        st = self.cloud.extras["rm"]
        quad = st[:, 0] * th0 * th0 + 2.0 * st[:, 1] * th0 * th1 + st[:, 2] * th1 * th1
        out = -0.5 * quad + st[:, 3] * th0 + st[:, 4] * th1
        out -= 0.5 * (self.prec0[0] * (th0 - self.mu0[0]) ** 2 + self.prec0[1] * (th1 - self.mu0[1]) ** 2)
        out -= self.prec01 * (th0 - self.mu0[0]) * (th1 - self.mu0[1])  # 0 for independent normals
        (lo0, hi0), (lo1, hi1) = (PARAMETER_BOUNDS[p] for p in PARAMETERS)
        inside = (th0 >= lo0) & (th0 <= hi0) & (th1 >= lo1) & (th1 <= hi1)
        return np.where(inside, out, -np.inf)

    def after_resample(self) -> None:
        c = self.cloud
        if not self.free.any() or c.model.noise_scale(c.model.reference_cycles) <= 0:
            return
        st = c.extras["rm"]
        m00 = st[:, 0] + self.prec0[0]
        m01 = st[:, 1] + self.prec01
        m11 = st[:, 2] + self.prec0[1]
        th0, th1 = c.log10_c, c.m
        if self.free.all():
            scale = 2.38 / math.sqrt(2.0)
            det = m00 * m11 - m01 * m01
            # the conditional covariance M⁻¹ = [[m11, −m01], [−m01, m00]]/det, factorised per particle
            l00, l10, l11 = cholesky_2x2(m11 / det, -m01 / det, m00 / det)
            z = c.rng.standard_normal((c.n, 2))
            p0 = th0 + scale * l00 * z[:, 0]
            p1 = th1 + scale * (l10 * z[:, 0] + l11 * z[:, 1])
        elif self.free[0]:
            z = c.rng.standard_normal(c.n)
            p0, p1 = th0 + 2.38 * z / np.sqrt(m00), th1
        else:
            z = c.rng.standard_normal(c.n)
            p0, p1 = th0, th1 + 2.38 * z / np.sqrt(m11)
        log_ratio = self._log_target(p0, p1) - self._log_target(th0, th1)
        accept = c.rng.random(c.n) < np.exp(np.minimum(log_ratio, 0.0))
        self.acceptance = float(accept.mean())
        c.log10_c = np.where(accept, p0, th0)
        c.m = np.where(accept, p1, th1)
