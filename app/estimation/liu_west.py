"""Liu–West kernel shrinkage of the static Paris parameters (SPEC §3, §4).

Static parameters in a particle filter lose their diversity with every
resampling.  Liu & West (2001) refresh them with a kernel that shrinks each
particle toward the cloud's weighted mean before adding noise, so the cloud's
mean and covariance are preserved exactly (no artificial inflation):

    θ_i' ~ N(a·θ_i + (1 − a)·θ̄,  h²·Σ),   a = (3δ − 1)/(2δ),  h² = 1 − a²,

with θ̄, Σ the weighted mean and covariance, δ ∈ (0, 1] the discount factor
(δ = 1: no kernel).  The ``joint`` kernel uses the full covariance, keeping the
strong log10 C–m correlation; ``marginal`` uses each parameter's own
variance.  A fixed parameter (a prior with sd = 0) gets no noise and stays
exactly fixed; the 2×2 covariance of the Paris pair is factorised analytically
(:func:`cholesky_2x2`, singular Σ allowed), larger ones through the
eigen-decomposition with negative round-off eigenvalues clipped to zero.
Results are then kept in the support by reflection at the bounds (a value
still outside after one reflection is clipped).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.estimation.arrays import Array


def shrinkage_factor(delta: float) -> float:
    """a = (3δ − 1)/(2δ), the Liu–West shrinkage of the discount factor δ."""
    if not 0.0 < delta <= 1.0:
        raise ValueError(f"delta must lie in (0, 1], got {delta!r}")
    return (3.0 * delta - 1.0) / (2.0 * delta)


def weighted_mean_cov(theta: Array, w: Array) -> tuple[Array, Array]:
    """Weighted mean (d,) and covariance (d, d) of a cloud ``theta`` (d, N), weights summing to 1."""
    mean = theta @ w
    dev = theta - mean[:, None]
    cov = (dev * w) @ dev.T
    return mean, 0.5 * (cov + cov.T)


def cholesky_2x2(s00: ArrayLike, s01: ArrayLike, s11: ArrayLike) -> tuple[Array, Array, Array]:
    """Lower factor (l00, l10, l11) of PSD 2×2 matrices, singular allowed (L·Lᵀ = Σ).

    l00 = √s00, l10 = s01/l00, l11 = √max(s11 − l10², 0); a zero first
    variance gives l10 = 0 and l11 = √s11.  Elementwise: floats give one
    factor (the Liu–West kernel), arrays one per element (the per-particle
    proposals of ``resample_move``).  Written out rather than
    ``np.linalg.cholesky``, which scales by the reciprocal (l10 = s01·(1/l00),
    a different last bit for about a quarter of matrices), refuses a singular
    Σ and takes several times as long on a stack of 2×2 matrices.
    """
    l00 = np.sqrt(np.maximum(s00, 0.0))
    positive = l00 > 0.0
    l10 = np.where(positive, np.divide(s01, np.where(positive, l00, 1.0)), 0.0)
    return l00, l10, np.sqrt(np.maximum(s11 - l10 * l10, 0.0))


def covariance_factor(cov: Array) -> Array:
    """A factor L with L·Lᵀ = cov, valid for singular (PSD) matrices.

    1×1 and 2×2 (the Paris pair) analytically; larger through the
    eigen-decomposition with negative round-off eigenvalues clipped.
    """
    d = cov.shape[0]
    if d == 1:
        return np.sqrt(np.clip(cov, 0.0, None))
    if d == 2:
        l00, l10, l11 = cholesky_2x2(float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1]))
        return np.array([[l00, 0.0], [l10, l11]])
    vals, vecs = np.linalg.eigh(cov)
    return vecs * np.sqrt(np.clip(vals, 0.0, None))


def reflect_into(x: Array, lo: float, hi: float) -> Array:
    """Reflect values at the bounds once, then clip what is still outside."""
    x = np.where(x < lo, 2.0 * lo - x, x)
    x = np.where(x > hi, 2.0 * hi - x, x)
    return np.clip(x, lo, hi)


def _varying(theta: Array) -> NDArray[np.bool_]:
    """Rows that are not constant: a constant row is a fixed parameter."""
    return theta.max(axis=1) > theta.min(axis=1)


def _kernel_1d(x: Array, w: Array, a: float, h: float, rng: np.random.Generator) -> Array:
    mean = float(w @ x)
    dev = x - mean
    sd = math.sqrt(max(float((w * dev) @ dev), 0.0))
    z = rng.standard_normal(x.shape[0])
    dev *= a
    dev += mean
    z *= h * sd
    dev += z
    return dev


def liu_west_pair(
    x0: Array,
    x1: Array,
    w: Array,
    delta: float,
    rng: np.random.Generator,
    kind: str = "joint",
    free: tuple[bool, bool] = (True, True),
    bounds: list[tuple[float, float]] | None = None,
) -> tuple[Array, Array]:
    """Liu–West kernel on a pair of parameter rows (log10 C, m), new arrays (SPEC §3).

    θ' = θ̄ + a·(θ − θ̄) + h·L·z with L the analytic Cholesky factor of the
    weighted covariance (``joint``) or the diagonal of sd's (``marginal``).
    A row with ``free`` False is returned unchanged and draws no noise; the
    noise is one ``standard_normal((n_free, N))`` call.  The inputs are not modified.
    """
    if kind not in KERNELS:
        raise ValueError(f"unknown Liu–West kernel {kind!r}; choose one of joint, marginal")
    a = shrinkage_factor(delta)
    f0, f1 = bool(free[0]), bool(free[1])
    if a == 1.0 or not (f0 or f1):
        return x0, x1
    h = math.sqrt(1.0 - a * a)
    if f0 and f1:
        m0, m1 = float(w @ x0), float(w @ x1)
        d0 = x0 - m0
        d1 = x1 - m1
        wd = w * d0
        s00, s01 = float(wd @ d0), float(wd @ d1)
        np.multiply(w, d1, out=wd)
        s11 = float(wd @ d1)
        if kind == "joint":
            l00, l10, l11 = map(float, cholesky_2x2(s00, s01, s11))
        else:
            l00, l10, l11 = math.sqrt(max(s00, 0.0)), 0.0, math.sqrt(max(s11, 0.0))
        z = rng.standard_normal((2, x0.shape[0]))
        z0, z1 = z[0], z[1]
        z1 *= h * l11
        if l10 != 0.0:
            np.multiply(z0, h * l10, out=wd)
            z1 += wd
        z0 *= h * l00
        d0 *= a
        d0 += m0
        d0 += z0
        d1 *= a
        d1 += m1
        d1 += z1
        new0, new1 = d0, d1
    elif f0:
        new0, new1 = _kernel_1d(x0, w, a, h, rng), x1
    else:
        new0, new1 = x0, _kernel_1d(x1, w, a, h, rng)
    if bounds is not None:
        out = []
        for row, ok, (lo, hi) in zip((new0, new1), (f0, f1), bounds, strict=True):
            if ok and (row.min() < lo or row.max() > hi):
                row = reflect_into(row, lo, hi)
            out.append(row)
        new0, new1 = out
    return new0, new1


def _liu_west_rows(theta: Array, w: Array, delta: float, rng: np.random.Generator, kind: str) -> Array:
    """Kernel on the rows of ``theta`` (d, N) for d ≠ 2 (the general path)."""
    a = shrinkage_factor(delta)
    free = _varying(theta)
    if a == 1.0 or not free.any():
        return theta.copy()
    out = theta.copy()
    sub = theta[free] if not free.all() else theta
    mean, cov = weighted_mean_cov(sub, w)
    h = np.sqrt(1.0 - a * a)
    z = rng.standard_normal((int(free.sum()), theta.shape[1]))
    moved = sub * a
    moved += ((1.0 - a) * mean)[:, None]
    if kind == "joint":
        moved += (h * covariance_factor(cov)) @ z
    else:
        moved += (h * np.sqrt(np.clip(np.diag(cov), 0.0, None)))[:, None] * z
    out[free] = moved
    return out


KERNELS = ("joint", "marginal")


def liu_west_move(
    theta: Array,
    w: Array,
    delta: float,
    rng: np.random.Generator,
    kind: str = "joint",
    bounds: list[tuple[float, float]] | None = None,
) -> Array:
    """Apply the ``kind`` kernel to ``theta`` (d, N) and keep row j inside ``bounds[j]`` (SPEC §3).

    Constant rows are fixed parameters (untouched, no noise).  For d = 2 this is
    :func:`liu_west_pair`.
    """
    if kind not in KERNELS:
        raise ValueError(f"unknown Liu–West kernel {kind!r}; choose one of joint, marginal")
    if theta.shape[0] == 2:
        free = _varying(theta)
        new0, new1 = liu_west_pair(theta[0], theta[1], w, delta, rng, kind, (bool(free[0]), bool(free[1])), bounds)
        return np.vstack((new0, new1))
    out = _liu_west_rows(theta, w, delta, rng, kind)
    if bounds is not None:
        for j, (lo, hi) in enumerate(bounds):
            row = out[j]
            if row.min() < lo or row.max() > hi:
                out[j] = reflect_into(row, lo, hi)
    return out
