"""Resampling schemes of the particle filter (SPEC §4).

Resampling replaces a weighted cloud by an equally weighted one whose copy
counts ``n_i`` have expectation ``n·w_i``.  Five schemes are offered; each takes
normalised weights and a seeded Generator and returns ancestor indices:

- ``multinomial``: n independent draws from the weights (the textbook scheme,
  the noisiest).
- ``systematic`` (default): one uniform offset, n evenly spaced positions.
- ``stratified``: one uniform in each of n equal strata.
- ``residual``: ``floor(n·w_i)`` deterministic copies, the remaining
  ``R = n − Σ floor(n·w_i)`` drawn multinomially from the residual weights
  ``(n·w_i − floor(n·w_i))/R``.  This is unbiased; a common variant that
  resamples the residuals *systematically* over a renormalised cumulative sum
  is not exactly unbiased, and neither is one that drops the residual step.
- ``metropolis`` (Murray, Lee & Jacob 2016): each output slot starts at its
  own particle and makes B rounds of "pick j uniformly, move there with
  probability min(1, w_j/w_k)".  It needs no cumulative sum (so no global
  reduction) and is only asymptotically unbiased in B; with B = 32 the bias is
  small unless the weights are very uneven.
"""

from __future__ import annotations

from functools import partial
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from app.estimation.arrays import Array

Resampler = Callable[..., NDArray[np.intp]]

DEFAULT_METROPOLIS_ROUNDS = 32


def _check(weights: Array, rng: np.random.Generator, n: int | None) -> tuple[Array, int]:
    w = np.asarray(weights, dtype=float)
    if w.ndim != 1 or w.size == 0:
        raise ValueError("weights must be a non-empty 1-D array")
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator")
    n_out = w.size if n is None else int(n)
    if n_out < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    return w, n_out


def _cumulative(w: Array) -> Array:
    """Normalised cumulative sum whose last entry is exactly 1 (guards round-off)."""
    c = np.cumsum(w)
    total = c[-1]
    if not np.isfinite(total) or total <= 0:
        raise ValueError("weights must have a positive finite sum")
    c /= total
    c[-1] = 1.0
    return c


def _search(cum: Array, positions: Array) -> NDArray[np.intp]:
    return np.searchsorted(cum, positions, side="right").clip(max=cum.size - 1)


def multinomial_resample(weights: Array, rng: np.random.Generator, n: int | None = None) -> NDArray[np.intp]:
    """Multinomial resampling: n i.i.d. ancestors drawn from the weights (SPEC §4)."""
    w, n_out = _check(weights, rng, n)
    return _search(_cumulative(w), rng.random(n_out))


def systematic_resample(weights: Array, rng: np.random.Generator, n: int | None = None) -> NDArray[np.intp]:
    """Systematic resampling: positions (U + k)/n, k = 0..n−1, one U ~ U(0,1) (SPEC §4).

    Particle i receives the positions in [c_{i−1}, c_i) of the cumulative
    weights, i.e. ceil(n·c_i − U) − ceil(n·c_{i−1} − U) copies: counted with
    one pass instead of a binary search per position (same ancestors up to
    round-off at exact ties), returned in ascending order.
    """
    w, n_out = _check(weights, rng, n)
    u = rng.random()
    edges = _cumulative(w)
    edges *= n_out
    edges -= u
    np.ceil(edges, out=edges)
    np.clip(edges, 0.0, n_out, out=edges)
    ends = edges.astype(np.intp)
    counts = np.diff(ends, prepend=0)
    return np.repeat(np.arange(w.size), counts)


def stratified_resample(weights: Array, rng: np.random.Generator, n: int | None = None) -> NDArray[np.intp]:
    """Stratified resampling: positions (U_k + k)/n with independent U_k (SPEC §4)."""
    w, n_out = _check(weights, rng, n)
    positions = (rng.random(n_out) + np.arange(n_out)) / n_out
    return _search(_cumulative(w), positions)


def residual_resample(weights: Array, rng: np.random.Generator, n: int | None = None) -> NDArray[np.intp]:
    """Unbiased residual resampling: floor(n·w) copies + multinomial on the residuals (SPEC §4)."""
    w, n_out = _check(weights, rng, n)
    total = w.sum()
    if not np.isfinite(total) or total <= 0:
        raise ValueError("weights must have a positive finite sum")
    expected = w * (n_out / total)
    copies = np.floor(expected).astype(np.intp)
    rest = n_out - int(copies.sum())
    fixed = np.repeat(np.arange(w.size), copies)
    if rest <= 0:
        return fixed[:n_out]
    residual = expected - copies
    extra = _search(_cumulative(residual), rng.random(rest))
    return np.concatenate((fixed, extra))


def metropolis_resample(
    weights: Array,
    rng: np.random.Generator,
    n: int | None = None,
    rounds: int = DEFAULT_METROPOLIS_ROUNDS,
) -> NDArray[np.intp]:
    """Metropolis resampling (Murray, Lee & Jacob 2016; SPEC §4).

    Output slot k starts at particle k mod N and makes ``rounds`` moves "pick j
    uniformly, accept with probability min(1, w_j/w_k)"; vectorised over slots,
    the only loop is over rounds.  Comparing ``U·w_k ≤ w_j`` avoids a division.
    A slot that never left a zero-weight particle (possible when most weights
    underflow to 0) is sent to the heaviest particle, so no zero-weight
    particle survives.
    """
    w, n_out = _check(weights, rng, n)
    if int(rounds) < 1:
        raise ValueError(f"rounds must be a positive integer, got {rounds!r}")
    if not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights must be finite, non-negative, with a positive sum")
    k = np.arange(n_out) % w.size
    wk = w[k]
    for _ in range(int(rounds)):
        j = rng.integers(0, w.size, size=n_out)
        wj = w[j]
        move = rng.random(n_out) * wk <= wj
        move &= wj > 0
        k = np.where(move, j, k)
        wk = np.where(move, wj, wk)
    stuck = wk <= 0
    if stuck.any():
        k[stuck] = int(np.argmax(w))
    return k


RESAMPLERS: dict[str, Resampler] = {
    "multinomial": multinomial_resample,
    "systematic": systematic_resample,
    "stratified": stratified_resample,
    "residual": residual_resample,
    "metropolis": metropolis_resample,
}


def get_resampler(name: str, rounds: int = DEFAULT_METROPOLIS_ROUNDS) -> Resampler:
    """The resampler registered as ``name``, as ``f(weights, rng, n=None)`` (SPEC §4).

    ``rounds`` is B for ``metropolis`` and ignored otherwise.  Unknown names
    raise ``ValueError`` listing the valid choices.
    """
    if name not in RESAMPLERS:
        raise ValueError(f"unknown resampler {name!r}; choose one of {', '.join(sorted(RESAMPLERS))}")
    if name == "metropolis":
        return partial(metropolis_resample, rounds=int(rounds))
    return RESAMPLERS[name]
