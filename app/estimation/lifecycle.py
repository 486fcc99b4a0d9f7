"""An estimator's life events: reconfiguration and renewal (SPEC §8).

A component's system can change under it and its part can be repaired or swapped; both are
records in the component's log, applied between two readings like a reading is, so a replay
of the log gives the same estimator bit for bit.

*Reconfiguration* (SPEC §8.1): the component takes a new particle count and disturbance
scale, which a revision of its FRAM system allocates (§2.4). A new count resamples the
posterior cloud to the new size by systematic resampling, drawn from the component's own
stream; a new scale acts from the next transition on and restarts the EM's window
(:meth:`~app.estimation.methods.base.Method.set_disturbance_scale`).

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
from typing import Literal

import numpy as np

from app.estimation.config import CrackPrior
from app.estimation.filter import ParticleCloud
from app.estimation.paris import ParisModel
from app.estimation.resamplers import systematic_resample


class BeforeLifeRecord(ValueError):
    """A reading that would fall before a life record already applied: before a renewal, or at or
    before the last reading a reconfiguration followed (its place in the log would move)."""


RenewalKind = Literal["repair", "replace"]
RENEWAL_KINDS: tuple[RenewalKind, ...] = ("repair", "replace")
#: Per-particle extras that describe the part's path, not the system: a replace starts them afresh.
PATH_EXTRAS = ("rm",)


def check_count(n_particles: object) -> int:
    """A new particle count: an integer ≥ 10 (ValueError otherwise)."""
    if isinstance(n_particles, bool) or not isinstance(n_particles, (int, np.integer)) or n_particles < 10:
        raise ValueError(f"n_particles must be an integer ≥ 10, got {n_particles!r}")
    return int(n_particles)


def check_scale(scale: object) -> float:
    """A new disturbance scale: finite and ≥ 0 (ValueError otherwise)."""
    value = float(scale)  # type: ignore[arg-type]
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"disturbance_scale must be finite and ≥ 0, got {scale!r}")
    return value


def resize_cloud(cloud: ParticleCloud, n_particles: int) -> None:
    """Resample the posterior cloud to ``n_particles`` equally weighted particles (SPEC §8.1).

    Systematic resampling from the component's stream; every per-particle array (the crack,
    the constants and each method's extras) follows its ancestor. Nothing is drawn when the
    count does not change.
    """
    n = check_count(n_particles)
    if n == cloud.n:
        return
    idx = systematic_resample(cloud.weights(), cloud.rng, n)
    cloud.a = cloud.a[idx]
    cloud.log10_c = cloud.log10_c[idx]
    cloud.m = cloud.m[idx]
    cloud.extras = {key: arr[idx] for key, arr in cloud.extras.items()}
    cloud.n = n
    cloud.logw = np.zeros(n)
    cloud.ess = float(n)


def renew_cloud(cloud: ParticleCloud, model: ParisModel, cycles: float, kind: RenewalKind,
                crack_m: CrackPrior) -> None:
    """The cloud's next life from ``cycles`` on (SPEC §8.2): fresh cracks, then (``replace``) constants
    from the prior with equal weights; the old life's readings leave the WOA window. Draw order: the
    cracks, then the constants, all from the component's stream. Raises ValueError for a renewal
    before the last reading, an unknown kind or a crack at or past the critical one."""
    if kind not in RENEWAL_KINDS:
        raise ValueError(f"unknown renewal kind {kind!r}; choose one of {', '.join(RENEWAL_KINDS)}")
    cycles = float(cycles)
    if not math.isfinite(cycles) or cycles < 0:
        raise ValueError(f"cycles must be finite and ≥ 0, got {cycles!r}")
    if cycles < cloud.cycles:
        raise ValueError(f"a renewal at {cycles:g} cycles lies before the last reading ({cloud.cycles:g})")
    if not crack_m.mean < model.a_crit:
        raise ValueError(f"the renewed crack ({crack_m.mean} m) must be shorter than the critical crack "
                         f"({model.a_crit:.6g} m)")
    cloud.a = model.draw_cracks(crack_m, cloud.n, cloud.rng)
    if kind == "replace":
        cloud.log10_c, cloud.m = model.draw_parameters(cloud.n, cloud.rng)
        cloud.logw = np.zeros(cloud.n)
        cloud.ess = float(cloud.n)
        for key in PATH_EXTRAS:
            if key in cloud.extras:
                cloud.extras[key] = np.zeros_like(cloud.extras[key])
    cloud.window = np.empty((0, 3))
    cloud.predicted = None
    cloud.degenerate = False
    cloud.cycles = cycles
