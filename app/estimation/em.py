"""Recursive EM for the coupling disturbance u (SPEC §4.1).

The disturbance u is a log-rate bias shared by all particles.  After each
measurement the filter knows, per particle, the log increment residual
``r_i = ln(Δa_i / g_i)`` (``g_i`` the deterministic increment at u = 0) and its
posterior weight ``w_i``.  Under the model the residual is Gaussian,

    r | u ~ N(u − s²/2, v),   v = s² + τ²,

where s is the step's log-normal increment scale and τ the per-particle jitter
of u the coupling-aware filter adds around û (τ = 0 gives the plain model).
The recursive Q-function with forgetting factor ρ is

    Q_k(u) = ρ·Q_{k−1}(u) + Σ_i w_i·ln p(r_i | u)
           = −½·A_k·u² + B_k·u − ½·C_k + const,
    A_k = ρ·A_{k−1} + W/v,   B_k = ρ·B_{k−1} + Σ w_i (r_i + s²/2)/v,
    C_k = ρ·C_{k−1} + Σ w_i (r_i + s²/2)²/v,      W = Σ w_i,

so three forgotten sums are all that is stored (O(1) memory, O(N) per step).

The filter feeds it through :func:`residual_message`: the residuals' weighted
moments before and after the measurement, with the prior divided out, give a
Gaussian message N(μ_k, V_k) on u per measurement, and
Q_k(u) = ρ·Q_{k−1}(u) + ln N(μ_k; u, V_k).  Feeding the posterior-weighted
residuals directly (:func:`q_statistics_update`) would anchor each step's
term at the û the particles were propagated with (their mean is û plus a
small posterior tilt), so û could move only by tilt·(1 − ρ) per step.
The M-step maximises Q_k(u) − u²/(2σ_u²) (a Gaussian prior on u of scale σ_u,
added once, not forgotten) by Adam gradient ascent warm-started at the previous
û (see :meth:`RecursiveEM.m_step` for the scaling that makes 50 iterations at
lr 0.05 enough).  The closed form û* = B_k/(A_k + 1/σ_u²) is used only by the
tests to check Adam; the reported standard error is se = (A_k + 1/σ_u²)^(-1/2),
from the curvature of the penalised Q.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Callable

import numpy as np

from app.estimation.arrays import Array
from app.estimation.estimator_config import EMConfig

ADAM_BETA1 = 0.5
ADAM_BETA2 = 0.999
ADAM_EPS = 1e-12
#: The warm-start distance to the optimum, in Adam learning-rate steps, after scaling.
ADAM_TARGET_STEPS = 5.0


def q_statistics_update(
    stats: tuple[float, float, float], r: Array, w: Array, s: float, tau: float, rho: float
) -> tuple[float, float, float]:
    """One recursive E-step: the forgotten sums (A, B, C) of Q_k (SPEC §4.1)."""
    v = s * s + tau * tau
    if not v > 0.0:
        raise ValueError("the residual variance s² + τ² must be positive")
    a_prev, b_prev, c_prev = stats
    x = r + 0.5 * s * s
    wx = w * x
    return (
        rho * a_prev + float(w.sum()) / v,
        rho * b_prev + float(wx.sum()) / v,
        rho * c_prev + float(wx @ x) / v,
    )


def q_message_update(
    stats: tuple[float, float, float], mean: float, var: float, rho: float
) -> tuple[float, float, float]:
    """Forgotten sums after one Gaussian message N(mean, var) on u: ln N(mean; u, var) joins Q (SPEC §4.1)."""
    if not (var > 0.0 and math.isfinite(var) and math.isfinite(mean)):
        raise ValueError("a message needs a finite mean and a positive finite variance")
    a_prev, b_prev, c_prev = stats
    return (rho * a_prev + 1.0 / var, rho * b_prev + mean / var, rho * c_prev + mean * mean / var)


def residual_message(r: Array, w_prior: Array, w_post: Array, s: float) -> tuple[float, float] | None:
    """Gaussian message on the shared u from one measurement's residuals (SPEC §4.1 E-step).

    The residuals r_i = ln(Δa_i/g_i) of the predicted particles have, under the
    weights they carried into the step (``w_prior``), the spread of the jitter
    and the increment noise; the measurement re-weights them (``w_post``).
    Matching both to Gaussians and dividing the prior out gives the likelihood
    of the step's log-rate excess, N(m_r; r, 1/λ) with

        λ = 1/v_post − 1/v_prior,   m_r = (μ_post/v_post − μ_prior/v_prior)/λ.

    For a *shared* u the step's excess is r = u + ln ε with ln ε ~ N(−s²/2, s²),
    so the message on u is N(m_r + s²/2, 1/λ + s²).  ``None`` when the
    measurement did not narrow the residuals (λ ≤ 0: no information).
    """
    wp = w_prior / w_prior.sum()
    wq = w_post / w_post.sum()
    mu0 = float(wp @ r)
    mu1 = float(wq @ r)
    d = r - mu0
    d *= d
    v0 = float(wp @ d)
    d = r - mu1
    d *= d
    v1 = float(wq @ d)
    if not (v1 > 0.0 and v0 > 0.0):
        return None
    lam = 1.0 / v1 - 1.0 / v0
    if not (lam > 0.0 and math.isfinite(lam)):
        return None
    m_r = (mu1 / v1 - mu0 / v0) / lam
    return m_r + 0.5 * s * s, 1.0 / lam + s * s


def q_value(stats: tuple[float, float, float], u: float) -> float:
    """Q_k(u) up to its constant: −½A u² + B u − ½C (SPEC §4.1)."""
    a, b, c = stats
    return -0.5 * a * u * u + b * u - 0.5 * c


def closed_form_disturbance(stats: tuple[float, float, float], prior_precision: float) -> float:
    """Maximiser of Q_k(u) − ½·u²·prior_precision: û* = B/(A + prior_precision)."""
    a, b, _ = stats
    total = a + prior_precision
    if not total > 0.0:
        return 0.0
    return b / total


def adam_maximise(grad: Callable[[float], float], x0: float, learning_rate: float, iterations: int) -> float:
    """Adam gradient ascent (Kingma & Ba 2015) on a scalar from ``x0``."""
    x, m, v = float(x0), 0.0, 0.0
    for t in range(1, int(iterations) + 1):
        g = grad(x)
        m = ADAM_BETA1 * m + (1.0 - ADAM_BETA1) * g
        v = ADAM_BETA2 * v + (1.0 - ADAM_BETA2) * g * g
        m_hat = m / (1.0 - ADAM_BETA1**t)
        v_hat = v / (1.0 - ADAM_BETA2**t)
        x += learning_rate * m_hat / (math.sqrt(v_hat) + ADAM_EPS)
    return x


@lru_cache(maxsize=64)
def normalised_adam_step(target: float, learning_rate: float, iterations: int) -> float:
    """Adam's end point on the normalised M-step problem, gradient ``target − z`` from z = 0.

    In the coordinates of :meth:`RecursiveEM.m_step` every measurement poses
    this same problem (only the sign of ``target`` changes), so Adam's run is
    computed once per setting and reused: the result is exactly what the
    iteration returns, at no per-measurement cost.
    """
    return adam_maximise(lambda z: target - z, 0.0, learning_rate, iterations)


class RecursiveEM:
    """Online estimate û of the coupling disturbance with its standard error (SPEC §4.1)."""

    def __init__(self, cfg: EMConfig, prior_scale: float) -> None:
        if not prior_scale > 0.0:
            raise ValueError("the disturbance prior scale σ_u must be positive for EM")
        self.cfg = cfg
        self.prior_precision = 1.0 / (prior_scale * prior_scale)
        self.stats: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.u: float = 0.0

    @property
    def curvature(self) -> float:
        """−d²/du² of the penalised Q-function: A_k + 1/σ_u²."""
        return self.stats[0] + self.prior_precision

    @property
    def standard_error(self) -> float:
        """se(û) = curvature^(-1/2)."""
        return 1.0 / math.sqrt(self.curvature)

    def m_step(self) -> float:
        """Adam ascent on the penalised Q, curvature-normalised and warm-started at û.

        The gradient at u is divided by the curvature (Newton direction), and
        Adam runs on z = (u − û_prev)/ℓ with ℓ = |Newton step|/(5·lr), so the
        optimum sits 5 learning-rate steps from the start whatever the data
        scale: Adam's step is scale-invariant, and at that distance 50
        iterations with β1 = 0.5 converge to ~1e-7 relative error.
        """
        a, b, _ = self.stats
        curv = a + self.prior_precision
        u0 = self.u
        newton = (b - curv * u0) / curv
        if newton == 0.0 or not math.isfinite(newton):
            return self.u
        lr = self.cfg.learning_rate
        length = abs(newton) / (ADAM_TARGET_STEPS * lr)
        # gradient (newton − length·z)/length = ±ADAM_TARGET_STEPS·lr − z: the same problem every step
        z = normalised_adam_step(math.copysign(ADAM_TARGET_STEPS * lr, newton), lr, int(self.cfg.iterations))
        self.u = u0 + length * z
        return self.u

    def step(self, r: Array, w: Array, s: float, tau: float) -> float:
        """E-step with residuals ``r`` and posterior weights ``w``, then the M-step; returns û."""
        if r.size and float(w.sum()) > 0.0 and s * s + tau * tau > 0.0:
            self.stats = q_statistics_update(self.stats, r, w / w.sum(), s, tau, self.cfg.forgetting)
        return self.m_step()

    def step_message(self, message: tuple[float, float] | None) -> float:
        """E-step with one Gaussian message (mean, var) on u (``None``: no data), then the M-step."""
        rho = self.cfg.forgetting
        if message is None:
            self.stats = (rho * self.stats[0], rho * self.stats[1], rho * self.stats[2])
        else:
            self.stats = q_message_update(self.stats, message[0], message[1], rho)
        return self.m_step()

    def to_array(self) -> Array:
        """(A, B, C, û) for serialisation."""
        return np.array([*self.stats, self.u], dtype=float)

    def load_array(self, values: Array) -> None:
        """Restore from :meth:`to_array`."""
        if values.shape != (4,):
            raise ValueError("EM statistics must have shape (4,)")
        self.stats = (float(values[0]), float(values[1]), float(values[2]))
        self.u = float(values[3])
