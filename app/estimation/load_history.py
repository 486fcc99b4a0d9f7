"""Crack growth through a recorded load history (SPEC §7.1).

A component's load is piecewise constant in its cycle count: the creation load
L_ref until the first record, then each record's load from its cycle count on.
Every geometry has ΔK(a; L) = L·f(a), so under load L the rate is
(L/L_ref)^{m_i} times the rate under L_ref, and because the Paris law is
autonomous (the rate depends on the crack, not on the cycle count), n cycles at
L grow particle i's crack exactly as n·(L/L_ref)^{m_i} cycles at L_ref do.  An
interval [N_k, N_{k+1}] split at its load records into segments n_s at L_s is
therefore, per particle, k_i = Σ_s n_s (L_s/L_ref)^{m_i} reference cycles
(:func:`effective_reference_cycles`), exactly, whatever the order of the
segments (the deterministic growth commutes: §7.1's G_i^{-1}(G_i(a) + Σ n_s L_s^m)).

The engine integrates the reference rate over k_i cycles as the rate scaled by
φ_i = k_i/ΔN over the real gap ΔN (:func:`load_rate_factor`): the same ODE run
φ_i times faster, so :meth:`~app.estimation.paris.ParisModel.deterministic_growth`
takes it as the log-rate shift ln φ_i added to u, with one scalar gap for all
particles and its usual sub-steps (:func:`growth_over_reference_cycles`).

How the filter's transition takes it (:meth:`ParticleCloud.propagate
<app.estimation.filter.ParticleCloud.propagate>`, with :func:`log_load_factor`): ``ParisModel.transition``
draws the increment noise ε ~ LogNormal(−s²/2, s²) with s = σ_w √(ΔN/ΔN_ref) on
the whole deterministic increment.  Under a load history it is called with
u + ln φ_i and the *real* gap ΔN, so the deterministic increment is the
load-history one while the noise keeps its scale in real cycles (SPEC §7.1: a
load change moves the mean, not the noise).  The ``g`` it returns is then
Δa_det·e^{−(u + ln φ_i)}, free of the load as well as of u; recursive EM
(SPEC §4.1, §7.3) needs the u-free increment *with* the load, g·φ_i, so that a
declared load change is explained by the loads and leaves û alone.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from app.estimation.arrays import Array
from app.estimation.duty import LoadKind, reference_load
from app.estimation.paris import Disturbance, ParisModel

#: A load history: (start_cycles, load) records, starts strictly increasing; L_ref holds before the first.
LoadSchedule = Sequence[tuple[float, float]]


def _finite(value: object, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{what} must be a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{what} must be finite, got {value!r}")
    return x


class LoadHistory(tuple):
    """A checked load history: (start_cycles, load) pairs, starts strictly increasing, with the starts
    and loads kept apart so that an interval finds its records by bisection, not by a scan.

    A component's history grows with every record (a historian's usage reports run to thousands):
    what an update, a window fitness or a RUL asks of it is the few records inside one interval.
    Measured: with 5,000 records, scanning (and re-checking) the history for every WOA candidate
    made a coupling_aware update at N = 1,000 take 0.45 s and a RUL 1.05 s; bisected, 0.6 ms and
    4 ms. ``python -m bench.duty_speed`` times the update at N = 10,000 with such a history.
    """

    #: the records where the load changes (a record at the load already holding, a usage report,
    #: only moves the clock), and their loads
    starts: tuple[float, ...]
    values: tuple[float, ...]

    def __new__(cls, pairs: Sequence[tuple[float, float]] = ()) -> LoadHistory:
        self = super().__new__(cls, pairs)
        changes = [p for j, p in enumerate(self) if j == 0 or p[1] != self[j - 1][1]]
        self.starts = tuple(p[0] for p in changes)
        self.values = tuple(p[1] for p in changes)
        return self

    def segments(self, cycles_from: float, cycles_to: float, load_ref: float) -> list[tuple[float, float, float]]:
        """[cycles_from, cycles_to] split at the records inside it: (start, end, load) per piece, the
        first at the load holding at ``cycles_from`` (``load_ref`` before the first record)."""
        first = bisect.bisect_right(self.starts, cycles_from)
        last = bisect.bisect_left(self.starts, cycles_to, lo=first)
        edges = [cycles_from, *self.starts[first:last], cycles_to]
        loads = [self.values[first - 1] if first else load_ref, *self.values[first:last]]
        return [(p, q, load) for p, q, load in zip(edges[:-1], edges[1:], loads, strict=True)]


def check_schedule(schedule: LoadSchedule) -> LoadHistory:
    """The schedule as a :class:`LoadHistory`; ValueError naming the record for a bad start or load
    (SPEC §7.1). Starts finite and strictly increasing (one load per cycle count: a caller that keeps
    several records at one count passes the one that holds), loads finite and > 0. A history already
    checked is returned as it is.
    """
    if isinstance(schedule, LoadHistory):
        return schedule
    out: list[tuple[float, float]] = []
    for j, record in enumerate(schedule):
        if not (isinstance(record, Sequence) and len(record) == 2):
            raise ValueError(f"schedule[{j}] must be a (start_cycles, load) pair, got {record!r}")
        start = _finite(record[0], f"schedule[{j}].start_cycles")
        load = _finite(record[1], f"schedule[{j}].load")
        if load <= 0.0:
            raise ValueError(f"schedule[{j}].load must be positive, got {record[1]!r}")
        if out and start <= out[-1][0]:
            raise ValueError(f"schedule[{j}].start_cycles ({start!r}) must be after the previous record's "
                             f"({out[-1][0]!r})")
        out.append((start, load))
    return LoadHistory(out)


def cycles_by_load(cycles_from: float, cycles_to: float, schedule: LoadSchedule,
                   load_ref: float) -> dict[float, float]:
    """Cycles of [cycles_from, cycles_to] spent at each load of the schedule (L_ref before the first record)."""
    lo = _finite(cycles_from, "cycles_from")
    hi = _finite(cycles_to, "cycles_to")
    if hi < lo:
        raise ValueError(f"cycles_to ({hi!r}) must not be before cycles_from ({lo!r})")
    spent: dict[float, list[float]] = {}
    for p, q, load in check_schedule(schedule).segments(lo, hi, float(load_ref)):
        spent.setdefault(load, []).append(q - p)
    return {load: math.fsum(parts) for load, parts in spent.items() if math.fsum(parts) > 0.0}


def effective_reference_cycles(cycles_from: float, cycles_to: float, schedule: LoadSchedule, m: ArrayLike,
                               load_ref: float) -> Array:
    """Per particle, k_i = Σ_s n_s (L_s/L_ref)^{m_i}: the interval in reference-load cycles (SPEC §7.1).

    ``schedule`` loads and ``load_ref`` share one unit.  Segments at the same load are
    summed before the power; an interval wholly at the reference load gives exactly its length.
    """
    ref = _finite(load_ref, "load_ref")
    if ref <= 0.0:
        raise ValueError(f"load_ref must be positive, got {load_ref!r}")
    mm = np.asarray(m, dtype=float)
    k = np.zeros(mm.shape)
    with np.errstate(over="ignore", under="ignore"):
        for load, n in cycles_by_load(cycles_from, cycles_to, schedule, ref).items():
            k += n if load == ref else n * np.power(load / ref, mm)
    return k


def load_rate_factor(cycles_from: float, cycles_to: float, schedule: LoadSchedule, m: ArrayLike,
                     load_ref: float) -> Array:
    """φ_i = k_i/ΔN, the mean rate multiplier of the loads over the interval (1 for an empty one)."""
    gap = _finite(cycles_to, "cycles_to") - _finite(cycles_from, "cycles_from")
    k = effective_reference_cycles(cycles_from, cycles_to, schedule, m, load_ref)
    if gap <= 0.0:
        return np.ones_like(k)
    return k / gap


def growth_over_reference_cycles(model: ParisModel, a: ArrayLike, log10_c: ArrayLike, m: ArrayLike,
                                 u: Disturbance, reference_cycles: ArrayLike) -> Array:
    """Noise-free crack after ``reference_cycles`` (per particle, ≥ 0) at the creation load (SPEC §7.1).

    One call of :meth:`ParisModel.deterministic_growth` over the largest of them, each particle's
    rate scaled by its share k_i/k_max (module docstring); a particle with k_i = 0 keeps its crack.
    One common count is passed through as it is.
    """
    x, k = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(reference_cycles, dtype=float))
    if not (np.all(np.isfinite(k)) and np.all(k >= 0.0)):
        raise ValueError("reference_cycles must be finite and non-negative")
    if k.size == 0:
        return x.copy()
    top = float(k.max())
    if top == 0.0:
        return x.copy()
    if float(k.min()) == top:
        return model.deterministic_growth(x, log10_c, m, u, top)
    still = k == 0.0
    with np.errstate(divide="ignore"):
        shift = np.log(np.where(still, top, k) / top)
    grown = model.deterministic_growth(x, log10_c, m, np.add(u, shift), top)
    return np.where(still, x, grown)


def propagate_through_loads(model: ParisModel, a: ArrayLike, log10_c: ArrayLike, m: ArrayLike, u: Disturbance,
                            cycles_from: float, cycles_to: float, schedule: LoadSchedule,
                            kind: LoadKind | None = None) -> Array:
    """Noise-free crack at ``cycles_to`` from ``a`` at ``cycles_from`` through the load history (SPEC §7.1).

    ``schedule`` loads are of ``kind`` (default: the kind of the model's creation load), which
    holds before the first record.  Exact across a load change inside a sub-step: the growth is
    that of :func:`effective_reference_cycles` at the creation load.
    """
    if kind is None:
        kind = "delta_p_n" if model.cfg.load.delta_p_n is not None else "delta_sigma_mpa"
    ref = reference_load(model, kind)
    k = effective_reference_cycles(cycles_from, cycles_to, schedule, m, ref)
    return growth_over_reference_cycles(model, a, log10_c, m, u, k)


def loads_over(schedule: LoadSchedule, cycles_from: float, cycles_to: float) -> list[float]:
    """The loads holding at some point of [cycles_from, cycles_to) (1.0, the creation ratio, before the first)."""
    return [load for _, _, load in check_schedule(schedule).segments(cycles_from, cycles_to, 1.0)]


def log_load_factor(schedule: LoadSchedule, cycles_from: float, cycles_to: float, m: ArrayLike) -> Array | None:
    """ln φ_i over the interval for a schedule of load *ratios* L/L_ref (SPEC §7.1); None when all are 1.

    The schedule is assumed checked (:func:`check_schedule`).  None means the interval runs wholly
    at the creation load, so the caller keeps its exact constant-load path.
    """
    if not schedule or cycles_to <= cycles_from or all(r == 1.0 for r in loads_over(schedule, cycles_from, cycles_to)):
        return None
    with np.errstate(divide="ignore"):
        return np.log(load_rate_factor(cycles_from, cycles_to, schedule, m, 1.0))


def reference_cycles_between(schedule: LoadSchedule, cycles_from: float, cycles_to: float,
                             m: ArrayLike) -> Array | float:
    """Per particle, the creation-load cycles k_i equivalent to [cycles_from, cycles_to] (a float when all at 1)."""
    if cycles_to <= cycles_from or not schedule or all(r == 1.0 for r in loads_over(schedule, cycles_from, cycles_to)):
        return float(cycles_to - cycles_from)
    return effective_reference_cycles(cycles_from, cycles_to, schedule, m, 1.0)
