"""The plain bootstrap filter (``pf``) and the hooks every method overrides (SPEC §4 table).

Every method runs the same bootstrap step (:meth:`Method.step`): Paris
transition, measurement update, ESS-triggered resampling followed by the Liu–West
kernel (resampling duplicates parameter values, the kernel makes them distinct
again; between resamplings the parameters stay as they are).  They differ in
hooks (:mod:`app.estimation.methods` lists them).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from app.estimation.arrays import Array
from app.estimation.config import LikelihoodName
from app.estimation.filter import ParticleCloud
from app.estimation.guard import DEGENERATE_ESS_FRACTION, DEGENERATE_SPREAD_FRACTION, REJUVENATION_FRACTION
from app.estimation.rul.forecast import DisturbanceForecast
from app.estimation.shift import ShiftTracker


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
