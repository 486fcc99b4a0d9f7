"""Network centrality and coupling loss degree (SPEC §2.3).

A unit matters to the system when it is well connected (*degree*) and when its
influence spreads evenly over many important neighbours (*local structure
entropy*: the Shannon entropy of its out-neighbours' shares of weighted degree).
The two are normalised by their maxima and blended with ``λ`` into the combined
*influence centrality* ``EC_i``. Multiplying by the unit's variability ``A_i``
gives the *coupling loss degree* ``CL_i``; its share of the total is the
*coupling index* ``κ_i``. Betweenness and PageRank are reported for information.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import overload

import networkx as nx
import numpy as np
from numpy.typing import NDArray

Values = Mapping[str, float] | Sequence[float] | NDArray[np.float64]
#: Values without unit ids, in the units' order.
Ordered = Sequence[float] | NDArray[np.float64]


def _as_array(x: Values) -> tuple[list[str] | None, NDArray[np.float64]]:
    if isinstance(x, Mapping):
        keys = list(x.keys())
        return keys, np.array([float(x[k]) for k in keys], dtype=float)
    return None, np.asarray(x, dtype=float)


def _out(keys: list[str] | None, arr: NDArray[np.float64]) -> dict[str, float] | NDArray[np.float64]:
    return arr if keys is None else {k: float(v) for k, v in zip(keys, arr, strict=True)}


def _safe_normalise(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """v / max(v), with 0/0 taken as 0 (SPEC §2.3)."""
    m = float(v.max()) if v.size else 0.0
    return np.zeros_like(v) if m == 0.0 else v / m


def degree_centrality(g: nx.DiGraph) -> dict[str, int]:
    """``DC_i = Σ_j (l_ij + l_ji)``: in-degree plus out-degree, unweighted (SPEC §2.3)."""
    return {n: int(g.in_degree(n) + g.out_degree(n)) for n in g.nodes}


def local_structure_entropy(g: nx.DiGraph, degree: Mapping[str, int] | None = None) -> dict[str, float]:
    """``E_i = −Σ_{j∈N⁺(i)} p_ij ln p_ij`` with ``p_ij = z_ij·DC_j / Σ_k z_ik·DC_k`` (SPEC §2.3).

    0 when the unit has at most one out-neighbour, and 0 when the denominator is 0.
    """
    dc = degree_centrality(g) if degree is None else degree
    result: dict[str, float] = {}
    for i in g.nodes:
        succ = list(g.successors(i))
        if len(succ) <= 1:
            result[i] = 0.0
            continue
        s = np.array([float(g.edges[i, j].get("weight", 1.0)) * dc[j] for j in succ], dtype=float)
        total = s.sum()
        if total <= 0.0:
            result[i] = 0.0
            continue
        p = s[s > 0] / total
        result[i] = float(-np.sum(p * np.log(p)))
    return result


@overload
def influence_centrality(dc: Mapping[str, float], e: Values, lam: float = 0.5) -> dict[str, float]: ...


@overload
def influence_centrality(dc: Ordered, e: Values, lam: float = 0.5) -> NDArray[np.float64]: ...


def influence_centrality(dc: Values, e: Values, lam: float = 0.5) -> dict[str, float] | NDArray[np.float64]:
    """``EC_i = λ·DC_i/max DC + (1 − λ)·E_i/max E``, 0/0 taken as 0 (SPEC §2.3).

    Accepts mappings (returns a dict keyed like ``dc``) or arrays (returns an array).
    """
    if not (isinstance(lam, (int, float)) and math.isfinite(lam) and 0.0 <= lam <= 1.0):
        raise ValueError(f"lambda must be in [0, 1], got {lam!r}")
    keys, d = _as_array(dc)
    _, ev = _as_array(e)
    if keys is not None and isinstance(e, Mapping):
        if set(keys) != set(e):
            raise ValueError("degree and entropy must cover the same units")
        ev = np.array([float(e[k]) for k in keys])
    if d.shape != ev.shape:
        raise ValueError(f"degree and entropy must have the same length, got {d.size} and {ev.size}")
    return _out(keys, lam * _safe_normalise(d) + (1.0 - lam) * _safe_normalise(ev))


@overload
def coupling_loss_degree(ec: Mapping[str, float], a: Values) -> dict[str, float]: ...


@overload
def coupling_loss_degree(ec: Ordered, a: Values) -> NDArray[np.float64]: ...


def coupling_loss_degree(ec: Values, a: Values) -> dict[str, float] | NDArray[np.float64]:
    """``CL_i = EC_i · A_i`` (SPEC §2.3)."""
    keys, ecv = _as_array(ec)
    _, av = _as_array(a)
    if keys is not None and isinstance(a, Mapping):
        if set(keys) != set(a):
            raise ValueError("influence centrality and variability must cover the same units")
        av = np.array([float(a[k]) for k in keys])
    if ecv.shape != av.shape:
        raise ValueError(f"EC and A must have the same length, got {ecv.size} and {av.size}")
    return _out(keys, ecv * av)


@overload
def coupling_index(cl: Mapping[str, float]) -> dict[str, float]: ...


@overload
def coupling_index(cl: Ordered) -> NDArray[np.float64]: ...


def coupling_index(cl: Values) -> dict[str, float] | NDArray[np.float64]:
    """``κ_i = CL_i / Σ_k CL_k``; all zero when the sum is zero (SPEC §2.3)."""
    keys, v = _as_array(cl)
    total = float(v.sum())
    return _out(keys, np.zeros_like(v) if total == 0.0 else v / total)


def betweenness(g: nx.DiGraph) -> dict[str, float]:
    """Normalised, unweighted directed betweenness (information only, SPEC §2.3).

    Unweighted because ``z_ij`` is a likelihood, not a distance.
    """
    return {k: float(v) for k, v in nx.betweenness_centrality(g, normalized=True, weight=None).items()}


def pagerank(g: nx.DiGraph) -> dict[str, float]:
    """PageRank with edge weights ``weight`` and damping 0.85 (information only, SPEC §2.3)."""
    if g.number_of_nodes() == 0:
        return {}
    return {k: float(v) for k, v in nx.pagerank(g, alpha=0.85, weight="weight").items()}
