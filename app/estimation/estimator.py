"""Public API of the estimation engine: one component's online estimator (SPEC §4).

``Estimator`` ties a validated model and estimator configuration to a particle
cloud and one of the five methods, takes measurements one at a time, and
answers state and RUL queries::

    est = Estimator.create(model=model_dict, estimator={"method": "pf"}, seed=7)
    est.update(1000, 0.0123)
    est.state()["crack_m"]["mean"]
    est.rul(quantiles=(0.05, 0.5, 0.95))
    blob = est.to_bytes(); est2 = Estimator.from_bytes(blob)

Reads (``state``, ``rul``, ``rul_distribution``) never touch the filter's
state or its random stream; a stochastic RUL uses its own Generator seeded by
(seed, number of updates), so it is reproducible and independent of how often
it is asked.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from app.estimation import guard, lifecycle, serialization
from app.estimation.bounds import STORED
from app.estimation.config import CrackPrior, ModelConfig
from app.estimation.defaults import DEFAULT_DISTURBANCE_SCALE, DEFAULT_N_PARTICLES
from app.estimation.duty import MAX_DUTY_BLOCKS, Duty, DutyBlock, reference_load
from app.estimation.estimator_config import EstimatorConfig
from app.estimation.filter import ParticleCloud
from app.estimation.load_history import check_schedule
from app.estimation.methods.base import Method
from app.estimation.methods.registry import make_method
from app.estimation.paris import ParisModel
from app.estimation.rul import hitting
from app.estimation.rul.distribution import RulDistribution
from app.estimation.rul.forecast import expected_hitting_times, spread_by_disturbance
from app.estimation.rul.summary import summarise_rul
from app.estimation.rul.under_duty import hitting_cycles_stochastic_under_duty, hitting_cycles_under_duty
from app.estimation.stats import summary

RUL_MODES = ("quadrature", "stochastic")
#: Key of the parameter snapshot the cloud keeps while its parameter arrays last.
_KEPT_PARAMETERS = "parameter_snapshot"
#: Default stochastic horizon: this many times the largest finite quadrature RUL.
STOCHASTIC_HORIZON_FACTOR = 3.0


def _finite_number(x: Any, name: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a number, got {type(x).__name__}")
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return x


def _horizon(horizon_cycles: Any) -> float | None:
    """A given horizon as a positive finite float (None stays None)."""
    if horizon_cycles is None:
        return None
    h = _finite_number(horizon_cycles, "horizon_cycles")
    if h <= 0:
        raise ValueError("horizon_cycles must be positive")
    return h


def _clean(d: dict[str, float]) -> dict[str, float | None]:
    return {k: (float(v) if math.isfinite(v) else None) for k, v in d.items()}


class Estimator:
    """Online particle-filter estimator of one component's crack (SPEC §4)."""

    def __init__(
        self,
        model_cfg: ModelConfig,
        estimator_cfg: EstimatorConfig,
        n_particles: int,
        disturbance_scale: float,
        seed: int,
        particles: dict[str, np.ndarray] | None = None,
    ) -> None:
        self.model_cfg = model_cfg
        self.estimator_cfg = estimator_cfg
        self.seed = int(seed)
        self.disturbance_scale = float(disturbance_scale)
        self.model = ParisModel(model_cfg)
        self.cloud = ParticleCloud(
            self.model, estimator_cfg, int(n_particles), np.random.default_rng(self.seed), particles
        )
        self.method: Method = make_method(estimator_cfg.method, self.cloud, self.disturbance_scale)
        #: the last load record's (kind, value) as given (set with the schedule, :meth:`set_loads`)
        self._latest_load: tuple[str, float] | None = None
        #: the life the tracker is in (1 until the first renewal, SPEC §8.2), where it started and
        #: the readings taken in it
        self.life = 1
        self.life_start_cycles = 0.0
        self.readings_in_life = 0
        #: a reading must lie after this (the last reading a reconfiguration followed, SPEC §8.1)
        self.record_floor = -math.inf

    # ----------------------------------------------------------- creation
    @classmethod
    def create(
        cls,
        model: ModelConfig | Mapping[str, Any],
        estimator: EstimatorConfig | Mapping[str, Any] | None = None,
        n_particles: int | None = None,
        disturbance_scale: float | None = None,
        seed: int | None = 42,
    ) -> "Estimator":
        """Validate the configurations and draw the prior cloud (SPEC §4).

        ``n_particles`` (if given) wins over ``estimator.n_particles``, else
        DEFAULT_N_PARTICLES; ``disturbance_scale`` likewise over
        ``estimator.disturbance_scale``, else DEFAULT_DISTURBANCE_SCALE.
        ``seed=None`` draws a fresh seed (stored, so the run stays reproducible).
        """
        model_cfg = model if isinstance(model, ModelConfig) else ModelConfig.model_validate(model)
        if estimator is None:
            est_cfg = EstimatorConfig()
        elif isinstance(estimator, EstimatorConfig):
            est_cfg = estimator
        else:
            est_cfg = EstimatorConfig.model_validate(estimator)
        n = n_particles if n_particles is not None else est_cfg.n_particles
        n = DEFAULT_N_PARTICLES if n is None else n
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 10:
            raise ValueError(f"n_particles must be an integer ≥ 10, got {n!r}")
        scale = disturbance_scale if disturbance_scale is not None else est_cfg.disturbance_scale
        scale = DEFAULT_DISTURBANCE_SCALE if scale is None else _finite_number(scale, "disturbance_scale")
        if scale < 0:
            raise ValueError("disturbance_scale must be non-negative")
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1, dtype=np.uint64)[0] >> 1)
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        return cls(model_cfg, est_cfg, int(n), float(scale), int(seed))

    # ------------------------------------------------------------ updates
    @property
    def cycles(self) -> float:
        return self.cloud.cycles

    @property
    def loads(self) -> tuple[tuple[float, float], ...]:
        """The declared load history, (start_cycles, L/L_ref) pairs with starts increasing (SPEC §7.1)."""
        return self.cloud.loads

    def set_loads(self, schedule: Sequence[tuple[float, float]], latest_load: tuple[str, float] | None = None) -> None:
        """Declare the load history the transitions integrate through (SPEC §7.1).

        ``schedule`` is (start_cycles, L/L_ref) pairs, starts strictly increasing and ratios
        > 0 (:func:`~app.estimation.duty.load_ratio` converts a load to its ratio); the
        creation load (ratio 1) holds before the first.  An input like the readings, set by
        the caller from its records and never stored with the state: changing a load before
        the last reading changes what a replay of the readings gives, not this tracker.
        ``latest_load`` (kind, value) is the last record's load as it was given, which the default
        duty states (its ratio is the schedule's last).
        """
        self.cloud.loads = check_schedule(schedule)
        self._latest_load = latest_load if self.cloud.loads else None

    @property
    def as_of_cycles(self) -> float:
        """The latest cycle count known (SPEC §7.4): the last reading's, or a later load record's."""
        loads = self.cloud.loads
        return max(float(self.cloud.cycles), loads[-1][0]) if loads else float(self.cloud.cycles)

    @property
    def load_kind(self) -> str:
        """The kind of the creation load (``delta_p_n`` or ``delta_sigma_mpa``), which load ratios refer to."""
        return "delta_p_n" if self.model_cfg.load.delta_p_n is not None else "delta_sigma_mpa"

    def current_load_ratio(self) -> float:
        """L/L_ref of the load holding at :attr:`as_of_cycles` (1.0 before any load record)."""
        loads = self.cloud.loads
        return loads[-1][1] if loads else 1.0

    def default_duty(self, kind: str | None = None) -> Duty:
        """The duty a RUL assumes when none is given (SPEC §7.4): the latest load until failure."""
        latest = self._latest_load
        if latest is not None and kind in (None, latest[0]):
            return Duty.constant(float(latest[1]), latest[0])  # type: ignore[arg-type]
        kind = kind or self.load_kind
        ref = reference_load(self.model, kind)
        ratio = self.current_load_ratio()
        return Duty.constant(ref if ratio == 1.0 else ratio * ref, kind)  # type: ignore[arg-type]

    def _duty_from_last_reading(self, future: Duty) -> Duty:
        """The recorded loads from the last reading to :attr:`as_of_cycles`, then ``future`` (SPEC §7.4).

        Consecutive records at one load are one block, so usage reports cost nothing.
        """
        ref = reference_load(self.model, future.kind)
        start, end = float(self.cloud.cycles), self.as_of_cycles
        blocks: list[DutyBlock] = []
        if end > start:
            for lo, hi, ratio in check_schedule(self.cloud.loads).segments(start, end, 1.0):
                load = ref if ratio == 1.0 else ratio * ref
                if blocks and blocks[-1].load == load:
                    blocks[-1] = DutyBlock(blocks[-1].cycles + (hi - lo), load=load)  # type: ignore[operator]
                else:
                    blocks.append(DutyBlock(hi - lo, load=load))
        if len(blocks) + len(future.blocks) > MAX_DUTY_BLOCKS:
            raise ValueError(f"the load history since the last reading and the duty have more than "
                             f"{MAX_DUTY_BLOCKS} blocks together")
        return Duty(tuple(blocks) + future.blocks, future.kind)

    @property
    def updates(self) -> int:
        return self.cloud.updates

    @property
    def awaiting_first_reading_of_life(self) -> bool:
        """A renewal started a life that has no reading yet (its first may be at the renewal's cycles)."""
        return self.life > 1 and self.readings_in_life == 0

    @property
    def n_particles(self) -> int:
        return self.cloud.n

    def _reading(self, cycles: Any, value: Any, sigma_m: Any) -> tuple[float, float, float]:
        """Validated (cycles, value, σ) of a reading, σ the model's σ_v unless ``sigma_m``."""
        cycles = _finite_number(cycles, "cycles")
        value = _finite_number(value, "value")
        if value < 0:
            raise ValueError(f"value must be a non-negative crack length, got {value!r}")
        if cycles <= self.record_floor:
            raise lifecycle.BeforeLifeRecord(
                f"cycles must be after {self.record_floor!r}, the last reading before a reconfiguration of this "
                f"component, got {cycles!r}")
        if self.cloud.updates == 0:
            if cycles < 0:
                raise ValueError(f"cycles must be ≥ 0, got {cycles!r}")
        elif self.life > 1 and self.readings_in_life == 0:  # a new life's first reading may be at its start
            if cycles < self.cloud.cycles:
                raise lifecycle.BeforeLifeRecord(f"cycles must not lie before the renewal at {self.cloud.cycles!r} "
                                                 f"(life {self.life} starts there), got {cycles!r}")
        elif cycles <= self.cloud.cycles:
            raise ValueError(f"cycles must be greater than the last measurement's ({self.cloud.cycles!r}), "
                             f"got {cycles!r}")
        if sigma_m is None:
            sigma = float(self.model_cfg.measurement_noise_m)
        else:
            sigma = _finite_number(sigma_m, "sigma_m")
            if sigma <= 0:
                raise ValueError(f"sigma_m must be positive, got {sigma!r}")
        return cycles, value, sigma

    def check(self, cycles: float, value: float, sigma_m: float | None = None) -> guard.ReadingCheck:
        """What the guards make of a reading, without applying it (docs/estimation.md "Bad readings").

        ``verdict`` is ``impossible`` (at or beyond the geometry's limit or
        ``max_plausible_m``), ``outlier`` (more than ``outlier_sigma`` predictive sds
        from the prediction) or ``ok``, whatever the policy; the session, its random
        stream included, is left exactly as it was.  Invalid arguments raise as in
        :meth:`update`.
        """
        cycles, value, sigma = self._reading(cycles, value, sigma_m)
        refused = guard.impossible(self.model_cfg, self.model.upper_limit_m, cycles, value)
        if refused is not None:
            return refused
        probe = guard.OutlierGate(cycles, value, sigma, self.model_cfg, self.estimator_cfg, probe=True)
        try:
            self.method.step(cycles, value, sigma, gate=probe)
        except guard.ReadingRefused:
            pass
        if probe.check is None:  # a step always consults its gate
            raise RuntimeError("the step did not consult the reading's gate")
        return probe.check

    def update(self, cycles: float, value: float, sigma_m: float | None = None, *,
               force: bool = False, treatment: str | None = None) -> str:
        """Assimilate one crack measurement taken at ``cycles`` (SPEC §3, §4); returns its treatment.

        The first measurement may be at cycles ≥ 0 (cycles count from 0, where
        the prior holds; a zero gap skips the transition); every later one must
        be strictly after the previous.  ``value`` must be finite and ≥ 0,
        ``sigma_m`` (overrides the model's σ_v) finite and > 0.

        The guards (:mod:`app.estimation.guard`) refuse an impossible reading
        and, under the ``reject`` policy, an outlier, by raising
        :class:`~app.estimation.guard.ReadingRefused` with the session unchanged;
        ``robust`` applies an outlier with the heavy-tailed likelihood.  ``force``
        applies a possible reading as it is, whatever the policy.  The answer is
        how it was applied: ``normal``, ``robust`` or ``forced``.  ``treatment``
        applies the reading exactly so, without any check (a replay of stored
        readings).
        """
        cycles, value, sigma = self._reading(cycles, value, sigma_m)
        if treatment is not None:
            if treatment not in guard.TREATMENTS:
                raise ValueError(f"unknown treatment {treatment!r}; choose one of {', '.join(guard.TREATMENTS)}")
            self.method.step(cycles, value, sigma, robust=treatment == "robust")
            self.readings_in_life += 1
            return treatment
        refused = guard.impossible(self.model_cfg, self.model.upper_limit_m, cycles, value)
        if refused is not None:
            raise guard.ReadingRefused(refused)
        if force or self.estimator_cfg.outliers == "accept":
            self.method.step(cycles, value, sigma)
            self.readings_in_life += 1
            return "forced" if force else "normal"
        gate = guard.OutlierGate(cycles, value, sigma, self.model_cfg, self.estimator_cfg)
        self.method.step(cycles, value, sigma, gate=gate)
        self.readings_in_life += 1
        return gate.treatment

    # ------------------------------------------------------- life events
    def reconfigure(self, n_particles: int | None = None, disturbance_scale: float | None = None,
                    after_cycles: float | None = None) -> None:
        """Take a system revision's particle count and disturbance scale (SPEC §8.1); None keeps a setting.

        A new count resamples the posterior to that size (app.estimation.lifecycle); a new scale acts
        from the next transition on and restarts the EM's window. ``after_cycles`` is the last reading
        the record follows (None: it precedes every reading): a later reading must lie after it, so the
        record keeps its place in the log.
        """
        scale = None if disturbance_scale is None else lifecycle.check_scale(disturbance_scale)
        if n_particles is not None:
            lifecycle.resize_cloud(self.cloud, n_particles)
        if after_cycles is not None:
            self.record_floor = max(self.record_floor, float(after_cycles))
        if scale is not None and scale != self.disturbance_scale:
            self.disturbance_scale = scale
            self.method.set_disturbance_scale(scale)

    def renew(self, cycles: float, kind: lifecycle.RenewalKind, crack_m: CrackPrior | Mapping[str, Any]) -> None:
        """End the current life at ``cycles`` and start the next from a fresh crack (SPEC §8.2).

        A ``repair`` keeps the constants' posterior, a ``replace`` draws them from the component's
        prior (app.estimation.lifecycle); ``cycles`` must not lie before the last reading.
        """
        prior = crack_m if isinstance(crack_m, CrackPrior) else CrackPrior.model_validate(crack_m)
        lifecycle.renew_cloud(self.cloud, self.model, cycles, kind, prior)
        if self.method.shift is not None:
            self.method.shift.new_life()
        self.life += 1
        self.life_start_cycles = float(cycles)
        self.readings_in_life = 0

    # -------------------------------------------------------------- reads
    def state(self) -> dict[str, Any]:
        """Posterior summary of the current cloud, JSON-safe (SPEC §5 state)."""
        c = self.cloud
        w = c.weights()
        by_crack = np.argsort(c.a)
        crack = summary(c.a, w, by_crack)
        pred = c.predicted
        return {
            "cycles": float(c.cycles),
            "as_of_cycles": self.as_of_cycles,
            "crack_m": _clean(crack),
            "log10_c": _clean(summary(c.log10_c, w, c.parameter_order("log10_c"))),
            "m": _clean(summary(c.m, w, c.parameter_order("m"))),
            "disturbance": _clean(self.method.disturbance()),
            "ess": float(c.ess),
            "n_particles": int(c.n),
            # the margin a_crit − a falls as a grows: its ascending order is the crack's reversed
            "margin_m": _clean(summary(self.model.margin(c.a), w, by_crack[::-1])),
            "outside_validity": bool(self.model.geometry.outside_validity(crack["mean"])),
            "predicted_crack_m": None if pred is None else _clean({"mean": pred[0], "sd": pred[1]}),
            "updates": int(c.updates),
            "life": self.life,
            "life_start_cycles": self.life_start_cycles,
            "method": self.estimator_cfg.method,
            "degenerate": bool(c.degenerate),
        } | ({} if self.method.shift is None else {"shift": self._shift_state(w)})

    def _shift_state(self, w: np.ndarray) -> dict[str, Any]:
        """The ``shift`` key of :meth:`state` (only with ``estimator.shift`` on): the events so far,
        the last one and the shift level's posterior now."""
        tracker = self.method.shift
        if tracker is None:
            raise RuntimeError("the shift state exists only with estimator.shift on")
        events = tracker.event_dicts()
        return {"events": len(events), "last": events[-1] if events else None, "level": tracker.level_summary(w)}

    @property
    def last_shift(self) -> dict[str, Any] | None:
        """The last ``rate_shift`` event detected (``estimator.shift`` on), else None (docs/estimation.md
        "Undeclared shifts"): detection cycles, the readings the change fell between, the ratio of growth
        rates exp(Δu) and its 90 % interval."""
        if self.method.shift is None or not self.method.shift.events.shape[0]:
            return None
        return self.method.shift.event_dict(self.method.shift.events[-1])

    @property
    def shift_events(self) -> list[dict[str, Any]]:
        """Every ``rate_shift`` event so far, oldest first ([] with the option off)."""
        return [] if self.method.shift is None else self.method.shift.event_dicts()

    def _rul_rng(self) -> np.random.Generator:
        return np.random.default_rng([self.seed, self.cloud.updates])

    def rul_distribution(self, horizon_cycles: float | None = None, mode: str = "quadrature",
                         a_crit: float | None = None, duty: Duty | None = None) -> RulDistribution:
        """Weighted RUL sample from :attr:`as_of_cycles` under ``duty`` (default :meth:`default_duty`)
        (SPEC §4.3, §7.4).

        The posterior after the last reading is carried, without a weight update, through the
        recorded loads to the clock, then through the duty: one hitting time per particle from the
        last reading less the cycles already run (a particle the model has failed by the clock
        counts as failed now, RUL 0).  At the creation load with the clock at the last reading this
        is :meth:`_rul_distribution_now` exactly.
        """
        if mode not in RUL_MODES:
            raise ValueError(f"unknown RUL mode {mode!r}; choose one of {', '.join(RUL_MODES)}")
        elapsed = self.as_of_cycles - float(self.cloud.cycles)
        if duty is None and elapsed == 0.0 and self.current_load_ratio() == 1.0:
            return self._rul_distribution_now(horizon_cycles, mode, a_crit)
        h = _horizon(horizon_cycles)
        whole = self._duty_from_last_reading(duty if duty is not None else self.default_duty())
        c = self.cloud
        forecast = self.method.forecast()
        w = c.weights()
        if mode == "stochastic":
            h = self.stochastic_horizon(h, a_crit, duty)
            t = hitting_cycles_stochastic_under_duty(self.model, c.a, c.log10_c, c.m, forecast, whole,
                                                     self._rul_rng(), h + elapsed, a_crit=a_crit)
            return RulDistribution(np.maximum(t - elapsed, 0.0), w, h)
        t = hitting_cycles_under_duty(self.model, c.a, c.log10_c, c.m, forecast.held(), whole, a_crit)
        spread = forecast.spread_in_quadrature and forecast.fluctuates()
        t = expected_hitting_times(t, forecast, with_fluctuation=spread)
        if spread:
            t, w = spread_by_disturbance(t, w, forecast, self.model.reference_cycles)
        if elapsed > 0.0:
            t = np.maximum(t - elapsed, 0.0)
        return RulDistribution(t, w, h)

    def _rul_distribution_now(self, horizon_cycles: float | None = None, mode: str = "quadrature",
                              a_crit: float | None = None) -> RulDistribution:
        """Weighted RUL sample of the current cloud (SPEC §4.3).

        ``quadrature``: deterministic hitting times, with the method's
        disturbance carried forward in expectation (a reverting deviation
        decays, :func:`~app.estimation.rul.forecast.reverting_time_change`) and, for a disturbance with
        a memory in cycles, its future fluctuation: in the mean rate
        (:func:`~app.estimation.rul.forecast.expected_hitting_times`) and as a three-point rule per
        particle (:func:`~app.estimation.rul.forecast.spread_by_disturbance`, so the sample has 3N
        entries then); ``stochastic``: forward
        simulation with the process noise and the disturbance's own dynamics,
        censored at ``horizon_cycles`` (default: 3 × the largest finite
        quadrature RUL).  ``a_crit`` asks for the cycles to another crack
        length than the model's failure crack (e.g. a fleet member's last reading).
        """
        if mode not in RUL_MODES:
            raise ValueError(f"unknown RUL mode {mode!r}; choose one of {', '.join(RUL_MODES)}")
        h = _horizon(horizon_cycles)
        c = self.cloud
        forecast = self.method.forecast()
        w = c.weights()
        if mode == "stochastic":
            h = self.stochastic_horizon(h, a_crit)
            t = hitting.hitting_cycles_stochastic(self.model, c.a, c.log10_c, c.m, forecast, self._rul_rng(), h,
                                                  a_crit=a_crit)
            return RulDistribution(t, w, h)
        t = hitting.hitting_cycles_quadrature(self.model, c.a, c.log10_c, c.m, forecast.held(), a_crit)
        spread = forecast.spread_in_quadrature and forecast.fluctuates()
        t = expected_hitting_times(t, forecast, with_fluctuation=spread)
        if spread:
            t, w = spread_by_disturbance(t, w, forecast, self.model.reference_cycles)
        return RulDistribution(t, w, h)

    def stochastic_horizon(self, horizon_cycles: float | None = None, a_crit: float | None = None,
                           duty: Duty | None = None) -> float:
        """The horizon a stochastic RUL simulates to: ``horizon_cycles``, or by default
        STOCHASTIC_HORIZON_FACTOR × the largest finite quadrature RUL from the clock under ``duty``
        (default :meth:`default_duty`), at least ΔN_ref."""
        h = _horizon(horizon_cycles)
        if h is not None:
            return h
        c = self.cloud
        forecast = self.method.forecast()
        elapsed = self.as_of_cycles - float(c.cycles)
        if duty is None and elapsed == 0.0 and self.current_load_ratio() == 1.0:
            t = hitting.hitting_cycles_quadrature(self.model, c.a, c.log10_c, c.m, forecast.held(), a_crit)
        else:
            whole = self._duty_from_last_reading(duty if duty is not None else self.default_duty())
            t = hitting_cycles_under_duty(self.model, c.a, c.log10_c, c.m, forecast.held(), whole, a_crit)
        t = expected_hitting_times(t, forecast, with_fluctuation=False) - elapsed
        finite = t[np.isfinite(t)]
        top = float(finite.max()) if finite.size else 0.0
        return max(STOCHASTIC_HORIZON_FACTOR * top, self.model.reference_cycles)

    def stochastic_work(self, horizon_cycles: float) -> int:
        """The cost of a stochastic RUL to ``horizon_cycles`` in particle-steps, known before it starts
        (:func:`~app.estimation.rul.hitting.stochastic_work`): what a service bounds."""
        h = _horizon(horizon_cycles)
        if h is None:
            raise ValueError("give the horizon; stochastic_horizon() gives the default one")
        return hitting.stochastic_work(self.model, self.cloud.n, h)

    def rul(
        self,
        quantiles: Sequence[float] = (0.05, 0.5, 0.95),
        horizon_cycles: float | None = None,
        mode: str = "quadrature",
        duty: Duty | None = None,
    ) -> dict[str, Any]:
        """RUL summary via :func:`~app.estimation.rul.summary.summarise_rul` from :attr:`as_of_cycles`, under ``duty``
        (default: the latest load until failure), with the ``assumed_duty`` stated (SPEC §4.3, §7.4)."""
        dist = self.rul_distribution(horizon_cycles, mode, duty=duty)
        out = summarise_rul(dist, self.as_of_cycles, quantiles, horizon_cycles)
        out["as_of_cycles"] = self.as_of_cycles
        out["assumed_duty"] = (duty if duty is not None else self.default_duty()).as_dicts()
        return out

    def memory_bytes(self) -> int:
        """Bytes held by the session's arrays: particles, weights, method state, the WOA window
        and what is kept derived from the parameters (what a cache of sessions pays per session)."""
        c = self.cloud
        arrays = [c.a, c.log10_c, c.m, c.logw, c.window, *c.extras.values(), *self.method.state_arrays().values()]
        if c._w is not None:
            arrays.append(c._w)
        total = sum(int(np.asarray(x).nbytes) for x in arrays)
        for _, value in c._derived.values():
            total += sum(int(getattr(v, "nbytes", 0)) for v in (value if isinstance(value, tuple) else (value,)))
        return total

    # ------------------------------------------------------ serialisation
    def snapshot(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The whole session as plain data: a JSON-able ``meta`` and named float64 arrays
        (:meth:`from_snapshot` restores it bit for bit; :mod:`app.estimation.serialization` encodes it)."""
        scalars, arrays = self.cloud.state_dict()
        method_arrays = self.method.state_arrays()
        if self.method.shift is not None:
            method_arrays.update(self.method.shift.state_arrays())
        meta = {
            "model": self.model_cfg.model_dump(mode="json"),
            "estimator": self.estimator_cfg.stored_dump(),
            "n_particles": self.cloud.n,
            "disturbance_scale": self.disturbance_scale,
            "seed": self.seed,
            "life": [self.life, self.life_start_cycles, self.readings_in_life,
                     None if math.isinf(self.record_floor) else self.record_floor],
            **scalars,
            "method_arrays": sorted(method_arrays),
        }
        arrays.update({f"method_{k}": v for k, v in method_arrays.items()})
        return meta, arrays

    @classmethod
    def from_snapshot(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> "Estimator":
        """The session :meth:`snapshot` described; ValueError if it is inconsistent."""
        # a stored configuration is read back as it was stored, even outside a bound added since
        model_cfg = ModelConfig.model_validate(meta["model"], context=STORED)
        est_cfg = EstimatorConfig.model_validate(meta["estimator"], context=STORED)
        n = int(meta["n_particles"])
        particles = {k: np.array(arrays[k], dtype=float) for k in ("a", "log10_c", "m")}
        if any(v.shape != (n,) for v in particles.values()) or arrays["logw"].shape != (n,):
            raise ValueError("particle arrays do not match n_particles")
        est = cls(model_cfg, est_cfg, n, float(meta["disturbance_scale"]), int(meta["seed"]), particles)
        est.cloud.load_state_dict(meta, arrays)
        life = meta.get("life")  # absent before renewals existed: the first life
        if life is not None:
            est.life, est.life_start_cycles, est.readings_in_life = int(life[0]), float(life[1]), int(life[2])
            est.record_floor = -math.inf if life[3] is None else float(life[3])
        else:
            est.readings_in_life = est.cloud.updates
        method_arrays = {k: np.array(arrays[f"method_{k}"], dtype=float) for k in meta["method_arrays"]}
        est.method.load_state_arrays(method_arrays)
        if est.method.shift is not None:
            est.method.shift.load_state_arrays(method_arrays)
        return est

    def to_bytes(self, detach_parameters: bool = False) -> bytes:
        """Versioned, checksummed snapshot of the whole session (see serialization.py).

        With ``detach_parameters`` it leaves log10 C and m to :meth:`parameters_bytes`,
        which changes only when they do, and is about half the size.
        """
        meta, arrays = self.snapshot()
        return serialization.encode(meta, arrays, self.parameters_bytes() if detach_parameters else None)

    def parameters_bytes(self) -> bytes:
        """Checksummed snapshot of the static parameters, the same object while they do not change."""
        c = self.cloud
        return c.kept_for_parameters(_KEPT_PARAMETERS, lambda: serialization.encode_parameters(c.log10_c, c.m))

    @classmethod
    def from_bytes(cls, blob: bytes, parameters: bytes | None = None) -> "Estimator":
        """Restore an estimator saved by :meth:`to_bytes` (and :meth:`parameters_bytes` if it
        was detached); ValueError if corrupt, foreign or not matching."""
        meta, arrays = serialization.decode(blob, parameters)
        try:
            est = cls.from_snapshot(meta, arrays)
        except ValueError:
            raise
        except (KeyError, TypeError) as exc:
            raise ValueError(f"malformed estimator snapshot: {exc}") from exc
        if meta["detached"]:  # the same blob is what parameters_bytes() gives while these arrays last
            if parameters is None:  # decode refuses a detached snapshot without them
                raise ValueError("a detached snapshot needs its parameter snapshot")
            kept = bytes(parameters)
            est.cloud.kept_for_parameters(_KEPT_PARAMETERS, lambda: kept)
        return est
