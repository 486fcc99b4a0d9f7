"""A component's particle count and disturbance scale from its unit's coupling (SPEC §2.4, §8.1).

The same rule at creation (app.services.assets) and at every revision or rebinding
(app.services.reconfiguration): the asset's ``coupling_aware`` components bound to units of its
system share ``particle_budget`` (``5000 ×`` their number without one) by coupling loss, and
each gets the disturbance scale ``σ_u · CL_i / max CL``, σ_u being its own
``estimator.disturbance_scale`` or the default. An explicit ``estimator.n_particles`` wins over
the allocation.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from typing import TypeVar

from app.estimation.defaults import DEFAULT_DISTURBANCE_SCALE, DEFAULT_N_PARTICLES
from app.fram.allocation import allocate_particles, disturbance_scales

K = TypeVar("K", bound=Hashable)


def coupled_settings(units: Mapping[K, str], losses: Mapping[str, float], budget: int | None,
                     explicit_n: Mapping[K, int | None],
                     base_scale: Mapping[K, float | None]) -> dict[K, tuple[int, float]]:
    """(particles, disturbance scale) of each coupling-aware component (``units``: component → its unit,
    each unit once), in ``units`` order. Raises ValueError for a budget below ``|U|·N_min``."""
    order = list(units.values())
    alloc = allocate_particles(budget or DEFAULT_N_PARTICLES * len(order), order, losses)
    relative = disturbance_scales(1.0, order, losses)
    out: dict[K, tuple[int, float]] = {}
    for key, unit in units.items():
        base = base_scale[key]
        out[key] = (explicit_n[key] or alloc[unit], float((DEFAULT_DISTURBANCE_SCALE if base is None else base)
                                                          * relative[unit]))
    return out
