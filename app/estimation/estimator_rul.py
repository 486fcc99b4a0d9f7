"""The clock, the default duty and the RUL queries of an :class:`~app.estimation.estimator.Estimator`
(SPEC §4.3, §7.4).

:class:`RulQueries` is a base of ``Estimator``: every method here reads the cloud and never changes
it, nor its random stream (a stochastic RUL draws from its own Generator seeded by (seed, number of
updates)). The estimator's state and updates are in ``estimator.py``; its stored form in
``estimator_storage.py``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from app.estimation.config import ModelConfig
from app.estimation.duty import MAX_DUTY_BLOCKS, Duty, DutyBlock, reference_load
from app.estimation.filter import ParticleCloud
from app.estimation.load_history import check_schedule
from app.estimation.methods.base import Method
from app.estimation.paris import ParisModel
from app.estimation.rul import hitting
from app.estimation.rul.distribution import RulDistribution
from app.estimation.rul.forecast import expected_hitting_times, spread_by_disturbance
from app.estimation.rul.summary import summarise_rul
from app.estimation.rul.under_duty import hitting_cycles_stochastic_under_duty, hitting_cycles_under_duty

RUL_MODES = ("quadrature", "stochastic")
#: Default stochastic horizon: this many times the largest finite quadrature RUL.
STOCHASTIC_HORIZON_FACTOR = 3.0


def finite_number(x: Any, name: str) -> float:
    """``x`` as a finite float; TypeError if it is not a number, ValueError if it is not finite."""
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
    h = finite_number(horizon_cycles, "horizon_cycles")
    if h <= 0:
        raise ValueError("horizon_cycles must be positive")
    return h


class RulQueries:
    """What an estimator answers about its future: the clock (:attr:`as_of_cycles`), the duty a RUL
    assumes and the RUL itself, quadrature or stochastic (SPEC §4.3, §7.4)."""

    # set by Estimator.__init__
    model_cfg: ModelConfig
    model: ParisModel
    cloud: ParticleCloud
    method: Method
    seed: int
    _latest_load: tuple[str, float] | None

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
