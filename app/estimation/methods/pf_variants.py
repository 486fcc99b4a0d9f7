"""``pf_mh`` and ``pf_upi``: the bootstrap step with Metropolis resampling, or a random-walk disturbance (SPEC §4).

- ``pf_mh``: resamples at every step with the Metropolis resampler.
- ``pf_upi``: u is a per-particle random walk, u_i += σ_u·√(ΔN/ΔN_ref)·z.
"""

from __future__ import annotations

import math

import numpy as np

from app.estimation.arrays import Array
from app.estimation.filter import ParticleCloud
from app.estimation.methods.base import Method
from app.estimation.rul.forecast import DisturbanceForecast


class PfMh(Method):
    """``pf_mh``: Metropolis resampling at every step (SPEC §4)."""

    name = "pf_mh"
    always_resample = True
    use_metropolis = True


class PfUpi(Method):
    """``pf_upi``: per-particle disturbance random walk, scale σ_u·√(ΔN/ΔN_ref) (SPEC §4)."""

    name = "pf_upi"

    def __init__(self, cloud: ParticleCloud, disturbance_scale: float) -> None:
        super().__init__(cloud, disturbance_scale)
        cloud.extras["u"] = np.zeros(cloud.n)

    def transition_disturbance(self, gap: float) -> Array | float:
        """Random walk of u_i, or with ``disturbance_memory_cycles`` an OU process about 0 (SPEC §4, §6)."""
        c = self.cloud
        if self.memory_cycles() is not None:
            if self.sigma_u > 0:
                c.extras["u"] = self.reverting_step(c.extras["u"], gap)
            return c.extras["u"]
        tau = c.disturbance_step_scale(self.sigma_u, gap)
        if tau > 0:
            c.extras["u"] = c.extras["u"] + tau * c.rng.standard_normal(c.n)
        return c.extras["u"]

    def rul_forecast(self) -> DisturbanceForecast:
        """A random walk holds u_i (its innovations spread the stochastic RUL); an OU u_i reverts to 0."""
        u = self.cloud.extras["u"]
        memory = self.memory_cycles()
        if memory is None:
            return DisturbanceForecast(level=u, walk_scale=self.sigma_u)
        return DisturbanceForecast(deviation=u, memory_cycles=memory, stationary_sd=self.sigma_u,
                                   spread_in_quadrature=True)

    def disturbance(self) -> dict[str, float]:
        w, u = self.cloud.weights(), self.cloud.extras["u"]
        mean = float(w @ u)
        return {"u": mean, "se": math.sqrt(max(float(w @ (u - mean) ** 2), 0.0))}
