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

The clock, the default duty and the RUL queries are in ``estimator_rul.py`` (:class:`RulQueries`),
the snapshot and its bytes in ``estimator_storage.py`` (:class:`StoredForm`), both bases of
``Estimator``. In the service an estimator is what a component's session holds (docs/sessions.md).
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
from app.estimation.estimator_config import EstimatorConfig
from app.estimation.estimator_rul import RulQueries, finite_number
from app.estimation.estimator_storage import KEPT_PARAMETERS, StoredForm
from app.estimation.filter import ParticleCloud
from app.estimation.load_history import check_schedule
from app.estimation.methods.base import Method
from app.estimation.methods.registry import make_method
from app.estimation.paris import ParisModel
from app.estimation.stats import summary


def _clean(d: dict[str, float]) -> dict[str, float | None]:
    return {k: (float(v) if math.isfinite(v) else None) for k, v in d.items()}


class Estimator(RulQueries, StoredForm):
    """Online particle-filter estimator of one component's crack (SPEC §4): the engine object. In the
    service a component's *session* holds one, stored as its snapshot and the records after it
    (docs/sessions.md, "Words")."""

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
        #: the life the estimator is in (1 until the first renewal, SPEC §8.2), where it started and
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
        scale = DEFAULT_DISTURBANCE_SCALE if scale is None else finite_number(scale, "disturbance_scale")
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
        the last reading changes what a replay of the readings gives, not this estimator.
        ``latest_load`` (kind, value) is the last record's load as it was given, which the default
        duty states (its ratio is the schedule's last).
        """
        self.cloud.loads = check_schedule(schedule)
        self._latest_load = latest_load if self.cloud.loads else None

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
        cycles = finite_number(cycles, "cycles")
        value = finite_number(value, "value")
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
            sigma = finite_number(sigma_m, "sigma_m")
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
        shift = self.method.shift
        if shift is None:
            raise RuntimeError("the shift state exists only with estimator.shift on")
        events = shift.event_dicts()
        return {"events": len(events), "last": events[-1] if events else None, "level": shift.level_summary(w)}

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
            est.cloud.kept_for_parameters(KEPT_PARAMETERS, lambda: kept)
        return est
