"""Particle-filter engine core: the cloud, log-weights, predict/update, resampling (SPEC §4).

A :class:`ParticleCloud` holds N particles — crack ``a`` (m), ``log10_c`` and
``m`` plus any per-particle extras a method needs (e.g. the disturbance of
``pf_upi``) — with their log-weights.  Log-weights are kept shifted so that
their maximum is 0: weights are ``exp(logw)/Σ exp(logw)`` without overflow and
without a log-sum-exp per step.  The generic bootstrap step is

1. *predict*: propagate each crack with the Paris transition over the gap;
2. *update*: add the measurement log-likelihood to the log-weights;
3. *resample* when the effective sample size falls below ``ess_threshold·N``
   (or always, for methods that ask), after which every log-weight is 0 and
   the methods refresh (log10 C, m) with the Liu–West kernel (SPEC §3):
   resampling duplicates parameter values, the kernel makes them distinct again.

Every random number comes from the cloud's own seeded Generator, in a fixed
order, so a run is reproducible bit for bit.  Summaries (quantiles, sorting)
are left to :mod:`app.estimation.estimator`; the step itself is O(N).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from app.estimation.arrays import Array
from app.estimation.config import LikelihoodName
from app.estimation.estimator_config import EstimatorConfig
from app.estimation.liu_west import covariance_factor, liu_west_pair, reflect_into
from app.estimation.load_history import LoadHistory, log_load_factor
from app.estimation.observation import log_likelihood
from app.estimation.paris import PARAMETER_BOUNDS, ParisModel, no_disturbance
from app.estimation.resamplers import get_resampler

T = TypeVar("T")
PARAMETERS = ("log10_c", "m")
_BOUNDS = [PARAMETER_BOUNDS[p] for p in PARAMETERS]


class ParticleCloud:
    """Weighted particles of one component and the core filter operations (SPEC §4)."""

    def __init__(
        self,
        model: ParisModel,
        cfg: EstimatorConfig,
        n_particles: int,
        rng: np.random.Generator,
        particles: dict[str, Array] | None = None,
    ) -> None:
        """Draw the prior cloud from ``rng``, or take ``particles`` as given (restore)."""
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator")
        if int(n_particles) < 1:
            raise ValueError("n_particles must be positive")
        self.model = model
        self.cfg = cfg
        self.n = int(n_particles)
        self.rng = rng
        init = model.initial_particles(self.n, rng) if particles is None else particles
        self.a: Array = np.array(init["a"], dtype=float)
        self.log10_c: Array = np.array(init["log10_c"], dtype=float)
        self.m: Array = np.array(init["m"], dtype=float)
        self.extras: dict[str, Array] = {}
        self._w: Array | None = None
        self.logw = np.zeros(self.n)
        #: Which of (log10 C, m) are free (prior sd > 0); fixed ones never move.
        self.free: tuple[bool, bool] = model.cfg.prior.paris_free()
        self.resample_fn = get_resampler(cfg.resampler, cfg.metropolis_rounds)
        self.metropolis_fn = get_resampler("metropolis", cfg.metropolis_rounds)
        self.window: Array = np.empty((0, 3))
        self.cycles = 0.0
        self.updates = 0
        self.ess = float(self.n)
        self.predicted: tuple[float, float] | None = None
        #: whether the last update was degenerate and the cloud rejuvenated (app.estimation.guard)
        self.degenerate = False
        #: values derived from parameter arrays, with the arrays they came from (see :meth:`_kept`)
        self._derived: dict[str, tuple[tuple[Array, ...], object]] = {}
        #: the declared load history as (start_cycles, L/L_ref) pairs (SPEC §7.1): an input the
        #: caller sets from its records, like the readings, never part of the stored state
        self.loads: LoadHistory = LoadHistory()

    # ------------------------------------------------------------- weights
    @property
    def logw(self) -> Array:
        """Log-weights, shifted to max 0.  Assigning them drops the cached weights."""
        return self._logw

    @logw.setter
    def logw(self, value: Array) -> None:
        self._logw = value
        self._w = None

    def weights(self) -> Array:
        """Normalised weights from the log-weights (cached, read-only array)."""
        if self._w is None:
            w = np.exp(self._logw)
            w /= w.sum()
            w.flags.writeable = False
            self._w = w
        return self._w

    def add_log_likelihood(self, ll: Array) -> Array:
        """logw += ll, re-shifted to max 0; returns the normalised weights.

        If no particle has a finite log-weight (cannot happen with finite
        likelihoods, kept as a guard) the weights fall back to uniform.
        """
        logw = self._logw
        logw += ll
        top = float(logw.max())
        if not math.isfinite(top):
            logw[:] = 0.0
        else:
            logw -= top
        self._w = None
        w = self.weights()
        self.ess = 1.0 / float(w @ w)
        return w

    def _kept(self, key: str, sources: tuple[Array, ...], compute: Callable[[], T]) -> T:
        """``compute()`` of the arrays ``sources``, kept while those very arrays last.

        Between resamplings the parameter arrays stay the same objects (every
        change assigns a new array), so what derives from them only is computed
        once.  The arrays are made read-only when a value is kept, so an
        in-place write, which would leave the value stale, fails loudly instead.
        """
        kept = self._derived.get(key)
        if kept is not None and all(old is new for old, new in zip(kept[0], sources, strict=True)):
            return kept[1]  # type: ignore[return-value]
        value = compute()
        for array in sources:
            array.flags.writeable = False
        self._derived[key] = (sources, value)
        return value

    def kept_for_parameters(self, key: str, compute: Callable[[], T]) -> T:
        """``compute()`` of the parameter arrays (log10 C, m), kept while they last (see :meth:`_kept`)."""
        return self._kept(key, (self.log10_c, self.m), compute)

    def parameter_order(self, name: str) -> NDArray[np.intp]:
        """Ascending argsort of the parameter array ``name`` (``log10_c`` or ``m``), kept while it lasts."""
        if name not in PARAMETERS:
            raise ValueError(f"no parameter {name!r}; choose one of {', '.join(PARAMETERS)}")
        values = getattr(self, name)
        return self._kept(f"order_{name}", (values,), lambda: np.argsort(values))

    # ------------------------------------------------------------- predict
    @property
    def theta(self) -> Array:
        """(2, N) matrix of the static parameters (log10 C, m), one row each."""
        return np.vstack((self.log10_c, self.m))

    def liu_west(self, w: Array) -> None:
        """Liu–West kernel shrinkage of (log10 C, m) with the configured kernel (SPEC §3).

        A parameter whose prior sd is 0 is fixed for the whole session (its
        particles are all equal and nothing ever moves them), decided from the
        configuration so a restored session draws exactly the same numbers.
        """
        self.log10_c, self.m = liu_west_pair(
            self.log10_c, self.m, w, self.cfg.liu_west_delta, self.rng, self.cfg.liu_west, self.free, _BOUNDS
        )

    def propagate(self, gap: float, u: Array | float, log_load: Array | None = None) -> tuple[Array, Array]:
        """Paris transition of every crack over ``gap`` cycles; returns (a_before, g) (SPEC §3, §7.1).

        With u = 0 the rate constants of the parameters are kept from step to step
        while the parameter arrays last (see :meth:`_kept`).  ``log_load`` (from
        :meth:`log_load_factor`) is ln φ_i of the declared loads over the gap: it
        enters the rate as a shift beside u, on the real gap, so the noise keeps its
        scale in real cycles; the ``g`` returned is then free of u but not of the
        load (g·φ_i), which is what recursive EM must see (SPEC §7.3).
        """
        a_prev = self.a
        if log_load is not None:
            self.a, g = self.model.transition(a_prev, self.log10_c, self.m, np.add(u, log_load), gap, self.rng)
            g *= np.exp(log_load)
            return a_prev, g
        rate = None
        if no_disturbance(u):
            rate = self.kept_for_parameters("rate", lambda: self.model.undisturbed_rate(self.log10_c, self.m))
        self.a, g = self.model.transition(a_prev, self.log10_c, self.m, u, gap, self.rng, rate=rate)
        return a_prev, g

    def log_load_factor(self, cycles_from: float, cycles_to: float) -> Array | None:
        """ln φ_i of the declared loads over [cycles_from, cycles_to] (SPEC §7.1), or None at the creation load.

        None (the transition is then exactly the one without a load history) when every load
        holding inside the interval is the creation load.
        """
        return log_load_factor(self.loads, cycles_from, cycles_to, self.m)

    def disturbance_step_scale(self, scale_per_ref: float, gap: float) -> float:
        """σ_u·√(ΔN/ΔN_ref): the random-walk scale of u over a gap (SPEC §4)."""
        return scale_per_ref * math.sqrt(gap / self.model.reference_cycles)

    # -------------------------------------------------------------- update
    def measurement_log_likelihood(self, y: float, sigma: float, kind: LikelihoodName | None = None) -> Array:
        """ln p(y | a_i) under the model's likelihood, or ``kind`` (SPEC §3)."""
        return log_likelihood(y, self.a, sigma, kind or self.model.cfg.likelihood)

    def push_window(self, cycles: float, y: float, sigma: float, length: int) -> None:
        """Keep the last ``length`` measurements (cycles, y, sigma) for WOA (SPEC §4.2)."""
        row = np.array([[cycles, y, sigma]], dtype=float)
        self.window = np.concatenate((self.window, row))[-int(length):]

    # ------------------------------------------------------------ resample
    def resample(self, w: Array, force: bool = False, metropolis: bool = False) -> bool:
        """Resample when ESS < ess_threshold·N (or when forced); returns whether it did (SPEC §4)."""
        if not force and self.ess >= self.cfg.ess_threshold * self.n:
            return False
        fn = self.metropolis_fn if metropolis else self.resample_fn
        idx = fn(w, self.rng, self.n)
        self.a = self.a[idx]
        self.log10_c = self.log10_c[idx]
        self.m = self.m[idx]
        for key, arr in self.extras.items():
            self.extras[key] = arr[idx]
        self.logw = np.zeros(self.n)
        w_uniform = np.full(self.n, 1.0 / self.n)
        w_uniform.flags.writeable = False
        self._w = w_uniform
        return True

    # ------------------------------------------------------- state dict
    def state_dict(self) -> tuple[dict[str, Any], dict[str, Array]]:
        """(scalars, arrays) that restore this cloud with :meth:`load_state_dict`, bit for bit.

        Scalars are JSON-able (the bit generator's state included); arrays are the particles,
        log-weights, the WOA window and each extra as ``extra_<name>``.
        """
        scalars = {"cycles": self.cycles, "updates": self.updates, "ess": self.ess,
                   "predicted": None if self.predicted is None else list(self.predicted),
                   "degenerate": bool(self.degenerate), "rng": self.rng.bit_generator.state,
                   "extras": sorted(self.extras)}
        arrays = {"a": self.a, "log10_c": self.log10_c, "m": self.m, "logw": self.logw, "window": self.window}
        arrays.update({f"extra_{k}": v for k, v in self.extras.items()})
        return scalars, arrays

    def load_state_dict(self, scalars: dict[str, Any], arrays: dict[str, Array]) -> None:
        """Take the state :meth:`state_dict` gave (particles were given at construction)."""
        self.logw = np.array(arrays["logw"], dtype=float)
        self.window = np.array(arrays["window"], dtype=float).reshape(-1, 3)
        self.extras = {k: np.array(arrays[f"extra_{k}"], dtype=float) for k in scalars["extras"]}
        self.cycles = float(scalars["cycles"])
        self.updates = int(scalars["updates"])
        self.ess = float(scalars["ess"])
        predicted = scalars["predicted"]
        self.predicted = None if predicted is None else (float(predicted[0]), float(predicted[1]))
        self.rng.bit_generator.state = scalars["rng"]
        self.degenerate = bool(scalars.get("degenerate", False))  # absent before the guards existed

    # ------------------------------------------------------- degeneracy
    def _prior_sd(self) -> Array:
        cov = self.model.cfg.prior.paris_cov()
        return np.sqrt(np.array([cov[0][0], cov[1][1]]))

    def parameters_collapsed(self, fraction: float) -> bool:
        """Whether a free parameter's spread (the cloud after resampling, equal weights) is
        below ``fraction`` of its prior sd (app.estimation.guard)."""
        prior_sd = self._prior_sd()
        for j, values in enumerate((self.log10_c, self.m)):
            if self.free[j] and float(np.std(values)) < fraction * prior_sd[j]:
                return True
        return False

    def rejuvenate(self, sigma: float, fraction: float) -> None:
        """Spread a collapsed cloud again so later readings can be learned from (app.estimation.guard).

        Each crack moves by N(0, σ²), σ the reading's noise sd (the reading itself says no
        more than that), reflected into (0, upper limit); the free parameters move by
        N(0, fraction²·Σ₀), Σ₀ the prior covariance, reflected into their supports. New
        arrays; one ``standard_normal((3, N))`` call.
        """
        z = self.rng.standard_normal((3, self.n))
        self.a = reflect_into(self.a + sigma * z[0], 0.0, self.model.upper_limit_m)
        free = np.array(self.free)
        if not free.any():
            return
        cov = np.array(self.model.cfg.prior.paris_cov(), dtype=float)
        cov[~free, :] = 0.0
        cov[:, ~free] = 0.0
        step = fraction * (covariance_factor(cov) @ z[1:])
        (lo0, hi0), (lo1, hi1) = _BOUNDS
        if free[0]:
            self.log10_c = reflect_into(self.log10_c + step[0], lo0, hi0)
        if free[1]:
            self.m = reflect_into(self.m + step[1], lo1, hi1)
