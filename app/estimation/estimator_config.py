"""Validated configuration of a component's estimator: the filter method and its tuning (SPEC §4).

The ``estimator`` object of a component of ``POST /v1/assets``; its sibling ``model`` is
:class:`app.estimation.config.ModelConfig`.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from app.estimation.bounds import LearningRate, LogSd, MemoryCycles, PositiveLogSd
from app.estimation.config import Fraction, StrictConfig

#: What a reading far outside the filter's prediction gets (docs/estimation.md "Bad readings").
OutlierPolicy = Literal["reject", "robust", "accept"]
MethodName = Literal["pf", "pf_mh", "pf_upi", "coupling_aware", "resample_move"]
ResamplerName = Literal["multinomial", "systematic", "stratified", "residual", "metropolis"]


class EMConfig(StrictConfig):
    """Recursive EM for the coupling disturbance (SPEC §4.1)."""

    forgetting: Fraction = 0.95
    learning_rate: LearningRate = 0.05
    iterations: Annotated[int, Field(ge=1, le=10_000, strict=True)] = 50
    #: σ of the Gaussian prior on û in the M-step; None: the disturbance scale σ_u. Set apart from
    #: σ_u, ``coupling_aware`` keeps its estimate of a sustained coupling bias (and its WOA) where
    #: the particles' disturbance has no fluctuation (σ_u = 0, e.g. a fleet that shows none).
    prior_scale: PositiveLogSd | None = None


class WOAConfig(StrictConfig):
    """Whale-optimisation particle migration (SPEC §4.2)."""

    iterations: Annotated[int, Field(ge=1, le=100, strict=True)] = 5
    window: Annotated[int, Field(ge=1, le=50, strict=True)] = 3
    worst_fraction: Fraction = 0.3
    #: Migrate only when the ESS of the cloud weighted by its window fitness is below this
    #: fraction of N (1 = at every measurement); see docs/estimation.md "WOA trigger".
    trigger_ess: Fraction = 0.5


#: A positive log-rate size or scale (at most 10).
LogRate = Annotated[float, Field(gt=0, le=10, strict=True, allow_inf_nan=False)]


class ShiftConfig(StrictConfig):
    """Undeclared rate shifts (app.estimation.shift, docs/estimation.md "Undeclared shifts"): given to a
    new ``coupling_aware`` component with independent priors unasked (with ``jump_gate`` 1 and
    ``jump_probability`` 0.1), asked for otherwise; ``null`` keeps it off.

    With it on, each particle carries a persistent log-rate level that can jump, so the filter
    follows a change of growth rate nobody declared; a detected change is a ``rate_shift`` event in
    the component's state and history, which alert rules (``engine_event: "rate_shift"``) and
    webhooks receive. The ``detect_*`` and ``settle_readings`` settings of the jump mode are its
    event rule: they decide what is reported and never move a particle, so the filter's numbers do
    not depend on them.
    """

    #: ``jump``: the level has rare jumps at every reading (a mixture transition; the measured choice);
    #: ``cusum``: a CUSUM on the standardised innovations widens the level on a detection
    mode: Literal["jump", "cusum"] = "jump"
    #: the log-rate change δ the detector looks for (both directions); the CUSUM was measured at 0.4
    detect_log_ratio: LogRate = 0.7
    #: ``jump``: an event needs the posterior probability of a change past δ (one direction) above this ...
    detect_probability: Annotated[float, Field(ge=0.5, lt=1, strict=True, allow_inf_nan=False)] = 0.8
    #: ... on this many consecutive readings
    detect_readings: Annotated[int, Field(ge=1, le=10, strict=True)] = 2
    #: ``jump``: for this many readings after an event the reference follows the posterior and no event
    #: is reported (the settling after the change, an overshoot's correction included)
    settle_readings: Annotated[int, Field(ge=0, le=100, strict=True)] = 6
    #: the CUSUM threshold h on the log-likelihood ratio (``cusum``)
    threshold: Annotated[float, Field(gt=0, le=100, strict=True, allow_inf_nan=False)] = 8.0
    #: the share of particles whose level a detection moves (``cusum``)
    jump_fraction: Fraction = 0.5
    #: sd of a jump of the level around 0 (``jump``) or around the detected size (``cusum``)
    jump_sd: LogRate = 1.0
    #: per particle and reading, the probability of a jump (``jump``; while the gate is open, with one)
    jump_probability: Fraction = 0.02
    #: ``jump``: the CUSUM threshold past which the level may jump (the gate opens; it closes when both
    #: sides are back at 0); None: the level may jump at every reading
    jump_gate: Annotated[float, Field(gt=0, le=100, strict=True, allow_inf_nan=False)] | None = None
    #: the log-rate change the gate's CUSUM looks for (both directions)
    gate_log_ratio: LogRate = 0.4


class EstimatorConfig(StrictConfig):
    """Filter method and tuning (SPEC §4). ``None`` means "use the default"."""

    method: MethodName = "coupling_aware"
    n_particles: Annotated[int, Field(ge=10, le=1_000_000, strict=True)] | None = None
    resampler: ResamplerName = "systematic"
    ess_threshold: Fraction = 0.5
    metropolis_rounds: Annotated[int, Field(ge=1, le=1000, strict=True)] = 32
    disturbance_scale: LogSd | None = None
    #: Memory 1/κ (cycles) of a mean-reverting (Ornstein–Uhlenbeck) disturbance whose
    #: stationary sd is ``disturbance_scale``; None keeps the random walk of SPEC §4
    #: (``pf_upi``) and the per-step decay ρ of ``coupling_aware`` (docs/fleets.md).  A new
    #: component of either is created with one (:func:`new_component_estimator`).
    disturbance_memory_cycles: MemoryCycles | None = None
    liu_west_delta: Fraction = 0.98
    liu_west: Literal["joint", "marginal"] = "marginal"
    #: A reading more than ``outlier_sigma`` predictive sds from the prediction is refused
    #: (``reject``), applied with a heavy-tailed likelihood (``robust``) or applied as it is
    #: (``accept``); docs/estimation.md "Bad readings".
    outliers: OutlierPolicy = "reject"
    outlier_sigma: Annotated[float, Field(gt=0, le=1e6, strict=True, allow_inf_nan=False)] = 8.0
    em: EMConfig = Field(default_factory=EMConfig)
    woa: WOAConfig = Field(default_factory=WOAConfig)
    #: Undeclared rate shifts (app.estimation.shift); None: off, every result as without it.
    shift: ShiftConfig | None = None

    def stored_dump(self) -> dict:
        """``model_dump(mode="json")`` without ``shift`` when it is off, so a snapshot is what it was."""
        out = self.model_dump(mode="json")
        if out.get("shift") is None:
            out.pop("shift", None)
        return out
