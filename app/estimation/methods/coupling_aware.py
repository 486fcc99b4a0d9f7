"""``coupling_aware``: an EM-estimated coupling disturbance and WOA migration (SPEC §4, §4.1, §4.2).

Each step uses u_i = û + δ_i with a per-particle deviation δ_i ← ρ·δ_i + σ_u·√(ΔN/ΔN_ref)·z
that decays like the EM memory, moves the worst particles by WOA after the prediction (the
rate-level part of a move goes into δ_i), and after the update runs recursive EM on the
residuals r_i = ln(Δa_i/g_i) of the particles WOA did not move.  With σ_u = 0 it is exactly
``pf`` (no jitter, no WOA, no EM, same random stream), unless ``em.prior_scale`` gives the EM
a prior of its own: then EM and WOA run and the deviations get no random kick.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from app.estimation.arrays import Array
from app.estimation.em import RecursiveEM, residual_message
from app.estimation.filter import PARAMETERS, ParticleCloud
from app.estimation.methods.base import Method
from app.estimation.paris import PARAMETER_BOUNDS
from app.estimation.rul.forecast import DisturbanceForecast
from app.estimation.window_fitness import WindowFitness
from app.estimation.woa import fitness_ess, whale_migration

_LN10 = math.log(10.0)
#: Whale coordinates (crack, log10 C, m) that WOA may move: the parameters only.
WOA_MOVABLE = np.array([False, True, True])


class CouplingAware(Method):
    """``coupling_aware``: EM-estimated disturbance + WOA migration (SPEC §4, §4.1, §4.2)."""

    name = "coupling_aware"

    def __init__(self, cloud: ParticleCloud, disturbance_scale: float) -> None:
        super().__init__(cloud, disturbance_scale)
        em_scale = cloud.cfg.em.prior_scale
        em_scale = self.sigma_u if em_scale is None else em_scale
        self.em = RecursiveEM(cloud.cfg.em, em_scale) if em_scale > 0 else None
        if self.em is not None:
            cloud.extras["du"] = np.zeros(cloud.n)
        self._u_step: Array | float = 0.0

    def set_disturbance_scale(self, scale: float) -> None:
        """A new σ_u restarts the EM's window (SPEC §8.1): its statistics are dropped, û is kept as the
        starting point, and the particles' deviations are scaled to the new σ_u. A scale of 0 (an
        unit left uncoupled) turns the EM off; a positive one after 0 turns it on at û = 0."""
        old = self.sigma_u
        super().set_disturbance_scale(scale)
        em_scale = self.cloud.cfg.em.prior_scale
        em_scale = self.sigma_u if em_scale is None else em_scale
        c = self.cloud
        if em_scale <= 0:
            self.em = None
            c.extras.pop("du", None)
            return
        u = 0.0 if self.em is None else self.em.u
        self.em = RecursiveEM(self.cloud.cfg.em, em_scale)
        self.em.u = u
        du = c.extras.get("du")
        c.extras["du"] = np.zeros(c.n) if du is None or old <= 0 else du * (self.sigma_u / old)

    def transition_disturbance(self, gap: float) -> Array | float:
        """u_i = û + δ_i, δ_i ← ρ·δ_i + τ·z: a per-particle deviation that decays like the EM memory.

        With ``disturbance_memory_cycles`` the deviation is an exact OU step in cycles instead
        (stationary sd σ_u), so its memory does not depend on how often readings arrive.
        """
        if self.em is None:
            return 0.0
        c = self.cloud
        if self.memory_cycles() is not None:
            du = self.reverting_step(c.extras["du"], gap)
        else:
            tau = c.disturbance_step_scale(self.sigma_u, gap)
            du = c.rng.standard_normal(c.n)
            du *= tau
            du += self.em.cfg.forgetting * c.extras["du"]
        c.extras["du"] = du
        self._u_step = du + self.em.u
        return self._u_step

    def after_predict(self, a_prev: Array, w: Array, gap: float, log_lik: Array | None = None) -> NDArray[np.intp]:
        if self.em is None:
            return np.empty(0, dtype=np.intp)
        c, model, u_i = self.cloud, self.cloud.model, self.shift_level(self._u_step)
        kind, window = model.cfg.likelihood, c.window
        # the window's last row is this measurement: its term is the step's own log-likelihood
        fitness_fn = WindowFitness(model, c.a, u_i, window, kind, fit_now=log_lik, loads=c.loads)
        fitness = fitness_fn.full(c.log10_c, c.m)
        if fitness_ess(c.logw, fitness) >= c.cfg.woa.trigger_ess * c.n:
            return np.empty(0, dtype=np.intp)
        x = np.column_stack((c.a, c.log10_c, c.m))
        # the crack coordinate is held (WOA_MOVABLE), so only the parameter supports bound moves
        lower = np.array([0.0, *(PARAMETER_BOUNDS[p][0] for p in PARAMETERS)])
        upper = np.array([model.upper_limit_m, *(PARAMETER_BOUNDS[p][1] for p in PARAMETERS)])
        x, _, moved = whale_migration(
            x, fitness, w, fitness_fn, lower, upper, c.cfg.woa, c.rng, movable=WOA_MOVABLE
        )
        if moved.size:
            # Gauge: the rate-level part of a move goes into the particle's disturbance
            # deviation δ_i, the slope part stays in (log10 C, m); the rate curve of
            # every particle (hence its fitness) is exactly the one WOA chose.
            lc, m_new = x[moved, 1], x[moved, 2]
            level = (_LN10 * (lc - c.log10_c[moved])
                     + (m_new - c.m[moved]) * model.geometry.log_delta_k_clipped(c.a[moved]))
            lo, hi = PARAMETER_BOUNDS["log10_c"]
            lc_kept = np.clip(lc - level / _LN10, lo, hi)
            level -= _LN10 * (lc_kept - (lc - level / _LN10))
            c.log10_c = c.log10_c.copy()
            c.m = c.m.copy()
            c.log10_c[moved] = lc_kept
            c.m[moved] = m_new
            du = c.extras["du"].copy()
            du[moved] += level
            c.extras["du"] = du
        return moved

    def after_update(
        self, w: Array, a_prev: Array, g: Array, u: Array | float, gap: float, moved: NDArray[np.intp],
        w_prior: Array | None = None,
    ) -> None:
        """Recursive EM on the residuals of the unmoved particles (SPEC §4.1, see em.residual_message)."""
        if self.em is None:
            return
        c = self.cloud
        inc = c.a - a_prev
        message = None
        if moved.size == 0 and g.min() > 0 and inc.min() > 0 and c.a.max() < c.model.upper_limit_m:
            # the usual case: every particle counts, so no mask and no gathers
            r, wq, wp = np.log(inc / g, out=inc), w, w_prior
        else:
            valid = (g > 0) & (inc > 0) & (c.a < c.model.upper_limit_m)
            valid[moved] = False
            r, wq = np.log(inc[valid] / g[valid]), w[valid]
            wp = None if w_prior is None else w_prior[valid]
        if wp is None:
            wp = wq
        if r.size and wp.sum() > 0 and wq.sum() > 0:
            message = residual_message(r, wp, wq, c.model.noise_scale(gap))
        u_before = self.em.u
        self.em.step_message(message)
        if self.memory_cycles() is not None and self.em.u != u_before:
            # The posterior re-weighting has already selected the deviations δ_i that match the
            # data; û taking up the same excess on top would count it twice.  With a mean-reverting
            # disturbance the EM therefore only splits u_i = û + δ_i into a shared part and the
            # particles' own (u_i unchanged): the shared part is spared the reversion of δ_i in
            # the transition (it fades with the EM's forgetting instead).  docs/fleets.md.
            c.extras["du"] = c.extras["du"] - (self.em.u - u_before)

    def rul_forecast(self) -> DisturbanceForecast:
        """û held, each δ_i reverting with the deviation's own memory (SPEC §4.3, §6).

        With ``disturbance_memory_cycles`` the disturbance is an OU process about 0 as a
        whole, so û + δ_i reverts with that memory.

        Without ``disturbance_memory_cycles`` the per-step decay ρ is turned into a memory in
        cycles at the mean gap ḡ of the readings in the WOA window (:func:`recent_gap`), ḡ/(−ln ρ),
        with the stationary sd of δ at that gap, σ_u·√(ḡ/ΔN_ref)/√(1 − ρ²), for the stochastic
        RUL (the quadrature carries the mean path only, docs/rul.md).  ρ = 1 holds δ_i.
        """
        if self.em is None:
            return DisturbanceForecast()
        c, du = self.cloud, self.cloud.extras["du"]
        memory = self.memory_cycles()
        if memory is not None:  # u is mean-reverting as a whole: û is its current mean, not a lasting bias
            return DisturbanceForecast(deviation=du + self.em.u, memory_cycles=memory, stationary_sd=self.sigma_u,
                                       spread_in_quadrature=True)
        rho = self.em.cfg.forgetting
        gap = recent_gap(c)
        if rho >= 1.0 or not gap > 0:
            return DisturbanceForecast(level=float(self.em.u), deviation=du)
        tau = c.disturbance_step_scale(self.sigma_u, gap)
        return DisturbanceForecast(level=float(self.em.u), deviation=du, memory_cycles=gap / -math.log(rho),
                                   stationary_sd=tau / math.sqrt(1.0 - rho * rho))

    def disturbance(self) -> dict[str, float]:
        if self.em is None:
            return {"u": 0.0, "se": 0.0}
        return {"u": float(self.em.u), "se": float(self.em.standard_error)}

    def state_arrays(self) -> dict[str, Array]:
        return {} if self.em is None else {"em": self.em.to_array()}

    def load_state_arrays(self, arrays: dict[str, Array]) -> None:
        if self.em is not None:
            self.em.load_array(arrays["em"])


def recent_gap(cloud: ParticleCloud) -> float:
    """Mean gap between the readings kept in the window (the cadence readings arrive at now).

    With one reading kept (``woa.window = 1``) the mean gap since cycle 0, cycles / updates,
    which counts a first reading's gap from cycle 0 too (the window is all the cloud keeps of
    its past readings); ΔN_ref before any reading.
    """
    if cloud.window.shape[0] >= 2:
        return float(np.diff(cloud.window[:, 0]).mean())
    return cloud.cycles / cloud.updates if cloud.updates and cloud.cycles > 0 else cloud.model.reference_cycles
