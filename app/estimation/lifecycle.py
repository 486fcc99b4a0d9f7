"""A tracker's life events: reconfiguration and renewal (SPEC §8).

A component's system can change under it and its part can be repaired or swapped; both are
records in the component's log, applied between two readings like a reading is, so a replay
of the log gives the same tracker bit for bit.

*Reconfiguration* (SPEC §8.1): the component takes a new particle count and disturbance
scale, which a revision of its FRAM system allocates (§2.4). A new count resamples the
posterior cloud to the new size by systematic resampling, drawn from the component's own
stream; a new scale acts from the next transition on and restarts the EM's window
(:meth:`~app.estimation.methods.Method.set_disturbance_scale`).

*Renewal* (SPEC §8.2): the current life ends at ``cycles`` and a new one starts there. The
crack is drawn afresh from the renewal's ``crack_m``. After a ``repair`` (same part, same
material) the Paris constants keep their posterior, weights included; after a ``replace``
they are drawn from the component's prior (the fleet fit it was created with, when it was
created ``from_fleet``: that prior is part of its stored model), with equal weights. The
readings of the old life leave the WOA window; the disturbance, a property of the system's
coupling and not of the part, is kept.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Literal

import numpy as np

from app.estimation.config import CrackPrior
from app.estimation.resamplers import systematic_resample

if TYPE_CHECKING:
    from app.estimation.estimator import Estimator

class BeforeLifeRecord(ValueError):
    """A reading that would fall before a life record already applied: before a renewal, or at or
    before the last reading a reconfiguration followed (its place in the log would move)."""


RenewalKind = Literal["repair", "replace"]
RENEWAL_KINDS: tuple[RenewalKind, ...] = ("repair", "replace")
#: Per-particle extras that describe the part's path, not the system: a replace starts them afresh.
PATH_EXTRAS = ("rm",)


def resize_cloud(est: Estimator, n_particles: int) -> None:
    """Resample ``est``'s posterior to ``n_particles`` equally weighted particles (SPEC §8.1).

    Systematic resampling from the component's stream; every per-particle array (the crack,
    the constants and each method's extras) follows its ancestor. Nothing is drawn when the
    count does not change.
    """
    if isinstance(n_particles, bool) or not isinstance(n_particles, (int, np.integer)) or n_particles < 10:
        raise ValueError(f"n_particles must be an integer ≥ 10, got {n_particles!r}")
    c = est.cloud
    n = int(n_particles)
    if n == c.n:
        return
    idx = systematic_resample(c.weights(), c.rng, n)
    c.a = c.a[idx]
    c.log10_c = c.log10_c[idx]
    c.m = c.m[idx]
    c.extras = {key: arr[idx] for key, arr in c.extras.items()}
    c.n = n
    c.logw = np.zeros(n)
    c.ess = float(n)


def reconfigure(est: Estimator, n_particles: int | None = None, disturbance_scale: float | None = None,
                after_cycles: float | None = None) -> None:
    """Take a revision's particle count and disturbance scale (SPEC §8.1); None keeps a setting.

    ``after_cycles`` is the last reading the record follows (None: it precedes every reading): a
    later reading must lie after it, so the record keeps its place in the log.
    """
    if disturbance_scale is not None:
        scale = float(disturbance_scale)
        if not math.isfinite(scale) or scale < 0:
            raise ValueError(f"disturbance_scale must be finite and ≥ 0, got {disturbance_scale!r}")
    if n_particles is not None:
        resize_cloud(est, n_particles)
    if after_cycles is not None:
        est.record_floor = max(est.record_floor, float(after_cycles))
    if disturbance_scale is not None and float(disturbance_scale) != est.disturbance_scale:
        est.disturbance_scale = float(disturbance_scale)
        est.method.set_disturbance_scale(est.disturbance_scale)


def renew(est: Estimator, cycles: float, kind: RenewalKind, crack_m: CrackPrior) -> None:
    """End the current life at ``cycles`` and start the next from a fresh crack (SPEC §8.2).

    ``cycles`` must not lie before the last reading. A ``repair`` keeps the constants' posterior,
    a ``replace`` draws them from the component's prior. Draw order: the cracks, then (replace)
    the constants, all from the component's stream.
    """
    if kind not in RENEWAL_KINDS:
        raise ValueError(f"unknown renewal kind {kind!r}; choose one of {', '.join(RENEWAL_KINDS)}")
    cycles = float(cycles)
    if not math.isfinite(cycles) or cycles < 0:
        raise ValueError(f"cycles must be finite and ≥ 0, got {cycles!r}")
    c = est.cloud
    if cycles < c.cycles:
        raise ValueError(f"a renewal at {cycles:g} cycles lies before the last reading ({c.cycles:g})")
    if not crack_m.mean < est.model.a_crit:
        raise ValueError(f"the renewed crack ({crack_m.mean} m) must be shorter than the critical crack "
                         f"({est.model.a_crit:.6g} m)")
    c.a = est.model.draw_cracks(crack_m, c.n, c.rng)
    if kind == "replace":
        c.log10_c, c.m = est.model.draw_parameters(c.n, c.rng)
        c.logw = np.zeros(c.n)
        c.ess = float(c.n)
        for key in PATH_EXTRAS:
            if key in c.extras:
                c.extras[key] = np.zeros_like(c.extras[key])
    c.window = np.empty((0, 3))
    c.predicted = None
    c.degenerate = False
    c.cycles = cycles
    est.life += 1
    est.life_start_cycles = cycles
    est.readings_in_life = 0
