"""Whale Optimisation Algorithm particle migration (SPEC §4.2).

The worst-fitting particles of a weighted cloud are moved toward regions of
higher fitness with the Whale Optimisation Algorithm of Mirjalili & Lewis
(2016); the fitness is any function of the candidates the caller passes (the
filter's is the window log-likelihood of :mod:`app.estimation.window_fitness`).
Particles are whales in normalised coordinates z = (x − x̄)/sd (weighted cloud
mean and sd per coordinate; a coordinate with sd = 0 is fixed and never moves).
For t = 1..T, ``a = 2 − 2t/T`` and, per whale and coordinate, ``A = 2a·r1 − a``,
``C = 2·r2``; per whale ``p ~ U(0,1)`` and ``l ~ U(−1,1)``, spiral constant b = 1:

- p < 0.5, |A| < 1: encircle the best, z' = z* − A·|C·z* − z|;
- p < 0.5, |A| ≥ 1: search around a random whale z_r, z' = z_r − A·|C·z_r − z|;
- p ≥ 0.5: spiral, z' = |z* − z|·e^{b·l}·cos(2πl) + z*.

(|A| is judged per coordinate, as in the reference implementation.)  Only the
worst fraction q of the cloud moves; a move is accepted only when it improves
the whale's fitness (greedy), and candidates are clipped into per-particle
boxes given by the caller intersected with a trust box of ±3 weighted sd
around the cloud mean: where the fitness is nearly flat along a ridge, greedy
moves without the box drift along it into implausible tails.  The best whale
z* is updated whenever a move beats it.  The loop runs over the T iterations
only; everything inside is vectorised over whales.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from app.estimation.arrays import Array
from app.estimation.estimator_config import WOAConfig
from app.estimation.stats import effective_sample_size, normalise_log_weights

Fitness = Callable[[Array, NDArray[np.intp]], Array]

SPIRAL_B = 1.0


def fitness_ess(logw: Array, fitness: Array) -> float:
    """ESS of the cloud reweighted by its fitness: (Σ v)²/Σ v², v_i = w_i·e^{fitness_i}.

    High when the particles fit about equally well (nothing to migrate), low
    when a part of the cloud fits badly; the caller compares it with a share
    of N (the filter's ``trigger_ess``).
    """
    try:
        w = normalise_log_weights(np.add(logw, fitness))
    except ValueError:  # no particle with a finite fitness
        return 0.0
    return effective_sample_size(w)


def worst_indices(fitness: Array, fraction: float) -> NDArray[np.intp]:
    """Indices of the ceil(q·N) particles with the lowest fitness (unordered)."""
    n = fitness.size
    k = min(n, max(1, int(math.ceil(fraction * n))))
    if k == n:
        return np.arange(n)
    return np.argpartition(fitness, k - 1)[:k]


def whale_migration(
    x: Array,
    fitness: Array,
    weights: Array,
    fitness_fn: Fitness,
    lower: Array,
    upper: Array,
    cfg: WOAConfig,
    rng: np.random.Generator,
    trust: float = 3.0,
    movable: NDArray[np.bool_] | None = None,
) -> tuple[Array, Array, NDArray[np.intp]]:
    """Move the worst fraction of the cloud by WOA with greedy acceptance (SPEC §4.2).

    ``x`` (N, d) physical coordinates, ``fitness`` (N,), ``weights`` (N,) the
    normalised weights used for the normalisation, ``fitness_fn(X, idx)`` the
    fitness of candidates X for the particles ``idx`` (always the same index
    array within one call, so it may cache per-particle quantities), ``lower``
    (N, d) or (d,) and ``upper`` (d,) the boxes, further narrowed to a trust box
    of ± ``trust`` weighted sd around the cloud mean (lower bounds win a
    conflict).  Random numbers are drawn for the free coordinates only, one
    ``random`` call per iteration (the random whale is floor(U·N) of one more
    uniform row) and one single-precision row for the spiral's l.  The
    iterations work on the worst-fraction subset only (free coordinates as
    (d_free, k) rows) and scatter back once.  Returns the new x, its fitness and the indices of the
    particles that moved at least once.
    """
    x = np.array(x, dtype=float, copy=True)
    fitness = np.array(fitness, dtype=float, copy=True)
    xt = np.ascontiguousarray(x.T)  # (d, N): per-coordinate rows, contiguous reductions
    center = xt @ weights
    dev = xt - center[:, None]
    dev *= dev
    spread = np.sqrt(np.clip(dev @ weights, 0.0, None))
    fixed = ~(xt.max(axis=1) > xt.min(axis=1)) | ~(spread > 0.0)
    if movable is not None:
        fixed |= ~np.asarray(movable, dtype=bool)
    cols = np.flatnonzero(~fixed)
    if cols.size == 0:
        return x, fitness, np.empty(0, dtype=np.intp)
    center, scale = center[cols][:, None], spread[cols][:, None]
    idx = worst_indices(fitness, cfg.worst_fraction)
    k, d, n = idx.size, cols.size, x.shape[0]
    # candidate buffer (d_all, k); its transpose is the (k, d_all) F-ordered candidate matrix
    cand_t = np.ascontiguousarray(x[idx].T)
    x_free = cand_t[cols]  # (d_free, k) accepted physical coordinates
    z = x_free - center
    z /= scale
    f = fitness[idx]
    low = lower[idx][:, cols].T if np.ndim(lower) == 2 else np.asarray(lower, dtype=float)[cols][:, None]
    hi = np.minimum(np.asarray(upper, dtype=float)[cols][:, None], center + trust * scale)
    lo = np.maximum(low, center - trust * scale)
    hi = np.maximum(hi, lo)
    best = int(np.argmax(fitness))
    z_best = ((xt[cols, best] - center[:, 0]) / scale[:, 0])[:, None]
    f_best = float(fitness[best])
    moved = np.zeros(k, dtype=bool)
    n_iter = int(cfg.iterations)
    big_a = np.empty((d, k))
    shrink = np.empty((d, k))
    spiral = np.empty((d, k))
    swirl = np.empty(k, dtype=np.float32)
    near = np.empty((d, k), dtype=bool)
    two_pi = np.float32(2.0 * math.pi)
    x_all = np.ascontiguousarray(xt[cols])  # (d_free, N) physical rows for the random-whale picks
    for t in range(1, n_iter + 1):
        a = 2.0 - 2.0 * t / n_iter
        draws = rng.random((2 * d + 2, k))  # A, C, p and the random-whale pick
        # the spiral factor e^{b·l}·cos(2πl) of a random l only scales a move: single precision suffices
        ell = rng.random(k, dtype=np.float32)
        np.multiply(draws[:d], 2.0 * a, out=big_a)
        big_a -= a
        big_c = draws[d : 2 * d]
        big_c *= 2.0
        ell *= 2.0
        ell -= 1.0
        pick_u = draws[2 * d + 1]
        pick_u *= n
        pick = pick_u.astype(np.intp)  # floor(U·N): uniform on 0..N−1 (U < 1)
        # z of the random whales, from the physical cloud (only k of them are needed)
        target = np.take(x_all, pick, axis=1)
        target -= center
        target /= scale
        # encircle the best (|A| < 1) or search around a random whale (|A| ≥ 1)
        np.abs(big_a, out=shrink)
        np.less(shrink, 1.0, out=near)
        target = np.where(near, z_best, target)
        np.multiply(big_c, target, out=shrink)
        shrink -= z
        np.abs(shrink, out=shrink)
        shrink *= big_a
        np.subtract(target, shrink, out=shrink)
        np.multiply(ell, two_pi, out=swirl)
        np.cos(swirl, out=swirl)
        ell *= SPIRAL_B
        np.exp(ell, out=ell)
        swirl *= ell
        np.subtract(z_best, z, out=spiral)
        np.abs(spiral, out=spiral)
        spiral *= swirl
        spiral += z_best
        cand_free = np.where(draws[2 * d] < 0.5, shrink, spiral)
        cand_free *= scale
        cand_free += center
        np.maximum(cand_free, lo, out=cand_free)
        np.minimum(cand_free, hi, out=cand_free)
        cand_t[cols] = cand_free
        f_new = fitness_fn(cand_t.T, idx)
        better = f_new > f
        if better.any():
            x_free = np.where(better, cand_free, x_free)
            cand_free -= center
            cand_free /= scale
            z = np.where(better, cand_free, z)
            f = np.where(better, f_new, f)
            moved |= better
            top = int(np.argmax(f))
            if f[top] > f_best:
                z_best, f_best = z[:, top : top + 1].copy(), float(f[top])
    rows = idx[moved]
    sub = x[rows]
    sub[:, cols] = x_free[:, moved].T
    x[rows] = sub
    fitness[rows] = f[moved]
    return x, fitness, rows
