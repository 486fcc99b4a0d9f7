"""Coupling-aware particle allocation and disturbance scales (SPEC §2.4).

A particle budget ``N`` is shared among the monitored units: every unit first
gets ``N_min`` particles, and what is left goes in proportion to the coupling
loss degree, so strongly coupled, variable units get a denser particle cloud.
Shares are rounded by the largest-remainder method (ties to the unit listed
first) so the counts add up to ``N`` exactly. The disturbance prior scale of a
unit is ``σ_u`` scaled by its coupling loss relative to the most coupled one.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from fractions import Fraction

#: Minimum particles per monitored unit (SPEC §2.4).
N_MIN_PARTICLES = 100


def _checked_losses(units: Sequence[str], coupling_loss: Mapping[str, float]) -> list[float]:
    if isinstance(units, str):
        raise TypeError("units must be a sequence of unit ids, not a single string")
    if len(units) == 0:
        raise ValueError("at least one unit is needed")
    seen: set[str] = set()
    losses: list[float] = []
    for u in units:
        if u in seen:
            raise ValueError(f"unit {u!r} is listed twice")
        seen.add(u)
        if u not in coupling_loss:
            raise ValueError(f"unknown unit {u!r}")
        v = float(coupling_loss[u])
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"coupling loss of {u!r} must be finite and non-negative, got {v!r}")
        losses.append(v)
    return losses


def allocate_particles(
    budget: int, units: Sequence[str], coupling_loss: Mapping[str, float], n_min: int = N_MIN_PARTICLES
) -> dict[str, int]:
    """``N_i = N_min + (N − |U|·N_min)·CL_i/Σ CL``, largest remainder, exact sum (SPEC §2.4).

    Split evenly when Σ CL = 0. Shares are computed in exact rational arithmetic so
    ties are real ties and go to the unit listed earlier. Raises ValueError for a
    budget below ``|U|·n_min``, empty, duplicate or unknown units.
    """
    if isinstance(budget, bool) or not isinstance(budget, int):
        raise TypeError(f"budget must be an integer, got {type(budget).__name__}")
    if isinstance(n_min, bool) or not isinstance(n_min, int) or n_min < 0:
        raise ValueError(f"n_min must be a non-negative integer, got {n_min!r}")
    losses = _checked_losses(units, coupling_loss)
    floor_total = len(units) * n_min
    if budget < floor_total:
        raise ValueError(
            f"budget {budget} is below {len(units)} units x {n_min} minimum particles = {floor_total}"
        )
    rest = budget - floor_total
    exact = [Fraction(v) for v in losses]
    total = sum(exact, Fraction(0))
    if total == 0:
        quotas = [Fraction(rest, len(units))] * len(units)
    else:
        quotas = [rest * v / total for v in exact]
    counts = [math.floor(q) for q in quotas]
    leftover = rest - sum(counts)
    order = sorted(range(len(units)), key=lambda k: (-(quotas[k] - counts[k]), k))
    for k in order[:leftover]:
        counts[k] += 1
    return {u: n_min + c for u, c in zip(units, counts, strict=True)}


def disturbance_scales(
    sigma_u: float, units: Sequence[str], coupling_loss: Mapping[str, float]
) -> dict[str, float]:
    """``σ_u,i = σ_u · CL_i / max_{k∈U} CL_k`` (SPEC §2.4); all 0 when every CL is 0.

    An uncoupled unit gets no disturbance, so its filter reduces to the plain one.
    """
    s = float(sigma_u)
    if not math.isfinite(s) or s < 0:
        raise ValueError(f"sigma_u must be finite and non-negative, got {sigma_u!r}")
    losses = _checked_losses(units, coupling_loss)
    top = max(losses)
    if top == 0.0:
        return {u: 0.0 for u in units}
    return {u: s * v / top for u, v in zip(units, losses, strict=True)}
