"""The five estimation methods on top of the filter core (SPEC §4 table).

Every method runs the same bootstrap step (:meth:`Method.step`): Paris
transition, measurement update, ESS-triggered resampling followed by the Liu–West
kernel (resampling duplicates parameter values, the kernel makes them distinct
again; between resamplings the parameters stay as they are).  They differ in
hooks:

- ``pf``: nothing added, u = 0.
- ``pf_mh``: resamples at every step with the Metropolis resampler.
- ``pf_upi``: u is a per-particle random walk, u_i += σ_u·√(ΔN/ΔN_ref)·z.
- ``coupling_aware``: each step uses u_i = û + δ_i with a per-particle
  deviation δ_i ← ρ·δ_i + σ_u·√(ΔN/ΔN_ref)·z that decays like the EM memory,
  moves the worst particles by WOA after the prediction (the rate-level part
  of a move goes into δ_i), and after the update runs recursive EM on the
  residuals r_i = ln(Δa_i/g_i) of the particles WOA did not move.  With
  σ_u = 0 it is exactly ``pf`` (no jitter, no WOA, no EM, same random stream),
  unless ``em.prior_scale`` gives the EM a prior of its own: then EM and WOA run
  and the deviations get no random kick.
- ``resample_move``: no Liu–West kernel (the parameters are static); after
  each resampling one random-walk Metropolis–Hastings move per particle on
  (log10 C, m) that leaves p(θ | crack path) invariant (see ``ResampleMove``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from app.estimation.arrays import Array
from app.estimation.config import LikelihoodName
from app.estimation.em import RecursiveEM, residual_message
from app.estimation.filter import PARAMETERS, ParticleCloud
from app.estimation.guard import DEGENERATE_ESS_FRACTION, DEGENERATE_SPREAD_FRACTION, REJUVENATION_FRACTION
from app.estimation.liu_west import cholesky_2x2
from app.estimation.paris import PARAMETER_BOUNDS
from app.estimation.rul import DisturbanceForecast
from app.estimation.shift import ShiftTracker
from app.estimation.window_fitness import WindowFitness
from app.estimation.woa import fitness_ess, whale_migration

_LN10 = math.log(10.0)
#: Whale coordinates (crack, log10 C, m) that WOA may move: the parameters only.
WOA_MOVABLE = np.array([False, True, True])


class Method:
    """Plain bootstrap filter with Liu–West parameters, u = 0 (``pf``)."""

    name = "pf"
    always_resample = False
    use_metropolis = False
    use_kernel = True
    #: ln φ_i of the declared loads over the step's gap (SPEC §7.1), None at the creation load
    log_load: Array | None = None

    def __init__(self, cloud: ParticleCloud, disturbance_scale: float) -> None:
        self.cloud = cloud
        self.sigma_u = float(disturbance_scale)
        #: undeclared rate shifts (``estimator.shift``, app.estimation.shift); None: off
        self.shift = None if cloud.cfg.shift is None else ShiftTracker(cloud, cloud.cfg.shift)

    # hooks ------------------------------------------------------------
    def transition_disturbance(self, gap: float) -> Array | float:
        return 0.0

    def after_predict(self, a_prev: Array, w: Array, gap: float, log_lik: Array | None = None) -> NDArray[np.intp]:
        """Hook after the prediction; ``log_lik`` is ln p(y | a_i) of the predicted cracks (None: not computed).

        Returns the indices of the particles it moved (a move may change the
        parameters and the disturbance, never the crack, so ``log_lik`` stays valid).
        """
        return np.empty(0, dtype=np.intp)

    def after_update(
        self, w: Array, a_prev: Array, g: Array, u: Array | float, gap: float, moved: NDArray[np.intp],
        w_prior: Array | None = None,
    ) -> None:
        """Hook after the measurement update: ``w`` posterior, ``w_prior`` the weights carried into the step."""
        return None

    def after_resample(self) -> None:
        return None

    def set_disturbance_scale(self, scale: float) -> None:
        """Take a new disturbance prior scale σ_u from the next transition on (SPEC §8.1)."""
        self.sigma_u = float(scale)

    def rul_forecast(self) -> DisturbanceForecast:
        """How u evolves over the remaining life, for the RUL (SPEC §4.3): here u = 0 throughout."""
        return DisturbanceForecast()

    def forecast(self) -> DisturbanceForecast:
        """:meth:`rul_forecast` with the shift level held on top (app.estimation.shift), if any."""
        forecast = self.rul_forecast()
        if self.shift is None or not self.shift.active():
            return forecast
        return replace(forecast, level=np.add(forecast.level, self.cloud.extras["shift"]))

    def shift_level(self, u: Array | float) -> Array | float:
        """``u`` with the shift level added when it is on (what a re-prediction of the window uses)."""
        if self.shift is None or not self.shift.active():
            return u
        return np.add(u, self.cloud.extras["shift"])

    def memory_cycles(self) -> float | None:
        """Memory 1/κ of a mean-reverting disturbance (``estimator.disturbance_memory_cycles``), or None."""
        return self.cloud.cfg.disturbance_memory_cycles

    def reverting_step(self, x: Array, gap: float) -> Array:
        """Exact Ornstein–Uhlenbeck step of ``x`` over ``gap`` cycles, stationary sd σ_u (SPEC §6).

        x ← φ·x + σ_u·√(1 − φ²)·z with φ = e^{−ΔN/memory}: one standard normal per particle.
        """
        c = self.cloud
        memory = self.memory_cycles()
        if memory is None:
            raise ValueError("a reverting disturbance needs disturbance_memory_cycles")
        phi = math.exp(-gap / memory)
        out = c.rng.standard_normal(c.n)
        out *= self.sigma_u * math.sqrt(1.0 - phi * phi)
        out += phi * x
        return out

    def disturbance(self) -> dict[str, float]:
        """{"u", "se"} reported in the state."""
        return {"u": 0.0, "se": 0.0}

    def state_arrays(self) -> dict[str, Array]:
        return {}

    def load_state_arrays(self, arrays: dict[str, Array]) -> None:
        return None

    # the step ---------------------------------------------------------
    def _save_point(self) -> tuple:
        """What the step changes before its gate decides: the cloud's and the method's fields
        (the step assigns new arrays, never writes into old ones) and the random stream."""
        c = self.cloud
        return dict(vars(c)), dict(c.extras), c.rng.bit_generator.state, dict(vars(self))

    def _restore(self, saved: tuple) -> None:
        cloud_fields, extras, rng_state, method_fields = saved
        c = self.cloud
        vars(c).update(cloud_fields)
        c.extras = extras
        c.rng.bit_generator.state = rng_state
        vars(self).update(method_fields)

    def step(self, cycles: float, y: float, sigma: float,
             gate: Callable[[tuple[float, float], float, float], bool] | None = None,
             robust: bool = False) -> None:
        """One measurement: predict, migrate, update, learn, resample (SPEC §4).

        ``gate`` (app.estimation.guard) sees the predicted crack (mean, sd), the predicted
        growth since the last reading and the cloud's lag behind that reading before the
        reading is applied, and says whether to apply it with the heavy-tailed likelihood;
        if it raises, the cloud is restored as it was before the step.  ``robust`` applies
        the reading with that likelihood without asking.  A degenerate update is flagged
        (``cloud.degenerate``) and the cloud rejuvenated (docs/estimation.md "Bad readings").
        """
        c = self.cloud
        gap = cycles - c.cycles
        w = c.weights()
        if gate is not None:  # where the cloud stood against the last reading: its lag behind the data
            saved = self._save_point()
            before = float(w @ c.a)
            lag = abs(float(c.window[-1, 1]) - before) if c.window.shape[0] else 0.0
        moved = np.empty(0, dtype=np.intp)
        a_prev: Array | None = None
        g: Array | None = None
        u: Array | float = 0.0
        self.log_load = None
        if gap > 0:
            if self.shift is not None:
                self.shift.before_predict(gap)
            u = self.transition_disturbance(gap)
            # the declared loads over the gap (SPEC §7.1); None at the creation load
            self.log_load = c.log_load_factor(c.cycles, cycles)
            if self.shift is not None:  # a detected shift acts like a load nobody declared (SPEC §7.3)
                self.log_load = self.shift.log_load(self.log_load)
            a_prev, g = c.propagate(gap, u, self.log_load)
        c.push_window(cycles, y, sigma, c.cfg.woa.window)
        mean = float(w @ c.a)
        dev = c.a - mean
        dev *= dev
        c.predicted = (mean, math.sqrt(max(float(w @ dev), 0.0)))
        if gate is not None:
            try:
                robust = gate(c.predicted, mean - before, lag) or robust
            except BaseException:
                self._restore(saved)
                raise
        kind: LikelihoodName | None = None
        if robust:
            kind = "student_t"
            # WOA's window fitness scores the reading with the model's likelihood: widen its
            # scale to the reading's own distance from the prediction so it hardly steers moves
            c.window[-1, 2] = max(sigma, abs(y - mean))
        log_lik = c.measurement_log_likelihood(y, sigma, kind)
        if a_prev is not None:  # the crack was propagated (gap > 0)
            moved = self.after_predict(a_prev, w, gap, log_lik)
        w_post = c.add_log_likelihood(log_lik)
        if a_prev is not None and g is not None:
            self.after_update(w_post, a_prev, g, u, gap, moved, w_prior=w)
        if self.shift is not None:
            self.shift.after_update(float(cycles), y, sigma, robust, w_post, u)
        collapsed = c.ess < DEGENERATE_ESS_FRACTION * c.n
        resampled = c.resample(w_post, force=self.always_resample or collapsed, metropolis=self.use_metropolis)
        if resampled:
            if self.use_kernel:
                c.liu_west(c.weights())
            self.after_resample()
            collapsed = collapsed or c.parameters_collapsed(DEGENERATE_SPREAD_FRACTION)
        if collapsed:
            c.rejuvenate(sigma, REJUVENATION_FRACTION)
        c.degenerate = collapsed
        c.cycles = float(cycles)
        c.updates += 1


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


class ResampleMove(Method):
    """``resample_move``: static parameters rejuvenated by one RW-MH move after resampling.

    Target of the move: p(θ | crack path) ∝ prior(θ)·Π_k p(a_k | a_{k−1}, θ),
    with the log-normal transition linearised at each step's midpoint crack ā_k:
    ln Δa_k ~ N(ln10·log10C + m·lnΔK(ā_k) + g(ā_k) + ln ΔN_k − s_k²/2, s_k²)
    (g the model's rate correction, 0 without one).  That is a
    Gaussian in θ whose sufficient statistics (S = Σ x xᵀ/s², b = Σ x y/s²,
    x = (ln 10, lnΔK(ā)), y = ln Δa − ln ΔN + s²/2) are accumulated per particle
    and resampled with it.  Moving θ given the path leaves the joint posterior
    of (path, θ) invariant, since the measurements depend on θ only through
    the path.  The proposal is θ' = θ + (2.38/√d)·L·z with L·Lᵀ the
    conditional covariance (S + prior precision)⁻¹ (depends on the path only,
    hence symmetric); moves outside PARAMETER_BOUNDS are rejected.
    """

    name = "resample_move"
    use_kernel = False

    def __init__(self, cloud: ParticleCloud, disturbance_scale: float) -> None:
        super().__init__(cloud, disturbance_scale)
        cloud.extras["rm"] = np.zeros((cloud.n, 5))
        prior = cloud.model.cfg.prior
        self.mu0 = np.array(prior.paris_mean())
        self.free = np.array(prior.paris_free())
        cov = np.array(prior.paris_cov())
        #: prior precision: diagonal (a fixed parameter has none), or the inverse of a joint block
        self.prec01 = 0.0
        if prior.paris is not None:
            prec = np.linalg.inv(cov)
            self.prec0, self.prec01 = np.array([prec[0, 0], prec[1, 1]]), float(prec[0, 1])
        else:
            var0 = np.diag(cov)
            self.prec0 = np.where(self.free, 1.0 / np.where(self.free, var0, 1.0), 0.0)

    def after_update(
        self, w: Array, a_prev: Array, g: Array, u: Array | float, gap: float, moved: NDArray[np.intp],
        w_prior: Array | None = None,
    ) -> None:
        c = self.cloud
        s = c.model.noise_scale(gap)
        if not s > 0:
            return
        inc = c.a - a_prev
        ok = (inc > 0) & (c.a < c.model.upper_limit_m)
        if not ok.any():
            return
        x1 = c.model.geometry.log_delta_k_clipped(0.5 * (a_prev[ok] + c.a[ok]))
        if self.log_load is not None:  # ln ΔK at the declared load: ln φ_i/m_i, exact for one load over the gap
            x1 = x1 + self.log_load[ok] / c.m[ok]
        y = np.log(inc[ok]) - math.log(gap) + 0.5 * s * s
        if c.model.correction is not None:  # the model-form correction g(ā) is part of the mean, not of θ
            y -= c.model.correction(0.5 * (a_prev[ok] + c.a[ok]))
        k = 1.0 / (s * s)
        st = c.extras["rm"]
        st[ok, 0] += k * _LN10 * _LN10
        st[ok, 1] += k * _LN10 * x1
        st[ok, 2] += k * x1 * x1
        st[ok, 3] += k * _LN10 * y
        st[ok, 4] += k * x1 * y

    def _log_target(self, th0: Array, th1: Array) -> Array:
        st = self.cloud.extras["rm"]
        quad = st[:, 0] * th0 * th0 + 2.0 * st[:, 1] * th0 * th1 + st[:, 2] * th1 * th1
        out = -0.5 * quad + st[:, 3] * th0 + st[:, 4] * th1
        out -= 0.5 * (self.prec0[0] * (th0 - self.mu0[0]) ** 2 + self.prec0[1] * (th1 - self.mu0[1]) ** 2)
        out -= self.prec01 * (th0 - self.mu0[0]) * (th1 - self.mu0[1])  # 0 for independent normals
        (lo0, hi0), (lo1, hi1) = (PARAMETER_BOUNDS[p] for p in PARAMETERS)
        inside = (th0 >= lo0) & (th0 <= hi0) & (th1 >= lo1) & (th1 <= hi1)
        return np.where(inside, out, -np.inf)

    def after_resample(self) -> None:
        c = self.cloud
        if not self.free.any() or c.model.noise_scale(c.model.reference_cycles) <= 0:
            return
        st = c.extras["rm"]
        m00 = st[:, 0] + self.prec0[0]
        m01 = st[:, 1] + self.prec01
        m11 = st[:, 2] + self.prec0[1]
        th0, th1 = c.log10_c, c.m
        if self.free.all():
            scale = 2.38 / math.sqrt(2.0)
            det = m00 * m11 - m01 * m01
            # the conditional covariance M⁻¹ = [[m11, −m01], [−m01, m00]]/det, factorised per particle
            l00, l10, l11 = cholesky_2x2(m11 / det, -m01 / det, m00 / det)
            z = c.rng.standard_normal((c.n, 2))
            p0 = th0 + scale * l00 * z[:, 0]
            p1 = th1 + scale * (l10 * z[:, 0] + l11 * z[:, 1])
        elif self.free[0]:
            z = c.rng.standard_normal(c.n)
            p0, p1 = th0 + 2.38 * z / np.sqrt(m00), th1
        else:
            z = c.rng.standard_normal(c.n)
            p0, p1 = th0, th1 + 2.38 * z / np.sqrt(m11)
        log_ratio = self._log_target(p0, p1) - self._log_target(th0, th1)
        accept = c.rng.random(c.n) < np.exp(np.minimum(log_ratio, 0.0))
        self.acceptance = float(accept.mean())
        c.log10_c = np.where(accept, p0, th0)
        c.m = np.where(accept, p1, th1)


def recent_gap(cloud: ParticleCloud) -> float:
    """Mean gap between the readings kept in the window (the cadence readings arrive at now).

    With one reading kept (``woa.window = 1``) the mean gap since cycle 0, cycles / updates,
    which counts a first reading's gap from cycle 0 too (the window is all the cloud keeps of
    its past readings); ΔN_ref before any reading.
    """
    if cloud.window.shape[0] >= 2:
        return float(np.diff(cloud.window[:, 0]).mean())
    return cloud.cycles / cloud.updates if cloud.updates and cloud.cycles > 0 else cloud.model.reference_cycles


METHODS: dict[str, type[Method]] = {
    "pf": Method,
    "pf_mh": PfMh,
    "pf_upi": PfUpi,
    "coupling_aware": CouplingAware,
    "resample_move": ResampleMove,
}


def make_method(name: str, cloud: ParticleCloud, disturbance_scale: float) -> Method:
    """Instantiate the method ``name`` on ``cloud`` (SPEC §4)."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose one of {', '.join(METHODS)}")
    method = METHODS[name](cloud, disturbance_scale)
    if method.shift is not None:  # the extras in the order a restored cloud has them, so snapshots match bytewise
        cloud.extras = dict(sorted(cloud.extras.items()))
    return method
