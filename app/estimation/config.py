"""Validated configuration of one monitored component (SPEC §3 and §4).

A component is described by two objects, exactly as they appear in a component
of ``POST /v1/assets``: ``model`` (geometry, load, failure criterion, priors and
noise levels of the Paris-law degradation model) and ``estimator`` (the filter
method and its tuning).  The same pydantic models validate the HTTP request
and the engine's ``Estimator.create`` arguments, so the service and library
users see identical rules and identical error locations.
"""

from __future__ import annotations

import math
from itertools import pairwise
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, model_validator

from app.estimation.bounds import (
    PARAMETER_BOUNDS,
    ForceRange,
    LearningRate,
    Length,
    LengthSd,
    LogSd,
    MemoryCycles,
    NoiseSd,
    Number,
    ParisCovariance,
    ParisSd,
    PositiveLogSd,
    ReferenceCycles,
    StressRange,
    Toughness,
    field_error,
    stored,
)
from app.estimation.geometry import GeometryType, critical_crack_length, make_geometry

#: A fraction in (0, 1].
Fraction = Annotated[float, Field(gt=0, le=1, strict=True, allow_inf_nan=False)]

LikelihoodName = Literal["gaussian", "student_t"]
#: What a reading far outside the filter's prediction gets (docs/estimation.md "Bad readings").
OutlierPolicy = Literal["reject", "robust", "accept"]
MethodName = Literal["pf", "pf_mh", "pf_upi", "coupling_aware", "resample_move"]
ResamplerName = Literal["multinomial", "systematic", "stratified", "residual", "metropolis"]


class StrictModel(BaseModel):
    """A pydantic model that refuses unknown fields: a misspelt key is an error, never silently ignored.

    Its numbers and booleans take the strict types of :mod:`app.estimation.bounds`: ``"700"`` is not
    a number and ``true`` is not 1, whether a body is read as JSON or as an already parsed object.
    """

    model_config = ConfigDict(extra="forbid")


class GeometryConfig(StrictModel):
    """Specimen geometry (SPEC §3). ``ct`` and ``mt`` need width and thickness."""

    type: GeometryType
    width_m: Length | None = None
    thickness_m: Length | None = None

    @model_validator(mode="after")
    def _dimensions_present(self) -> "GeometryConfig":
        if self.type in ("ct", "mt"):
            missing = [f for f in ("width_m", "thickness_m") if getattr(self, f) is None]
            if missing:
                raise ValueError(f"geometry '{self.type}' requires {', '.join(missing)}")
        return self


class LoadConfig(StrictModel):
    """Cyclic load range: a force range in newtons or a stress range in MPa."""

    delta_p_n: ForceRange | None = None
    delta_sigma_mpa: StressRange | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> "LoadConfig":
        if (self.delta_p_n is None) == (self.delta_sigma_mpa is None):
            raise ValueError("give exactly one of delta_p_n or delta_sigma_mpa")
        return self


class NormalPrior(StrictModel):
    """A normal prior of log10 C or m; ``sd = 0`` fixes the quantity at ``mean``.

    The mean must lie in the parameter's support (:data:`~app.estimation.bounds.PARAMETER_BOUNDS`),
    which :class:`PriorConfig` checks, knowing which parameter it is.
    """

    mean: Number
    sd: ParisSd = 0.0


class CrackPrior(NormalPrior):
    """The normal prior of the initial crack length (m); ``sd = 0`` fixes it at ``mean``."""

    mean: Length
    sd: LengthSd = 0.0


class JointNormalPrior(StrictModel):
    """A joint normal prior on (log10 C, m) (SPEC §3, §6): mean vector and covariance.

    The covariance must be finite, symmetric (relative tolerance 1e-9) and positive
    definite; log10 C and m are strongly correlated in real data (ρ ≈ −0.99 across
    the Virkler panels), which independent normals cannot express.
    """

    mean: Annotated[list[Number], Field(min_length=2, max_length=2)]
    cov: Annotated[list[Annotated[list[ParisCovariance], Field(min_length=2, max_length=2)]],
                   Field(min_length=2, max_length=2)]

    @model_validator(mode="after")
    def _positive_definite(self) -> "JointNormalPrior":
        (s00, s01), (s10, s11) = self.cov
        if not math.isclose(s01, s10, rel_tol=1e-9, abs_tol=1e-300):
            raise ValueError(f"cov must be symmetric, got cov[0][1] = {s01!r} and cov[1][0] = {s10!r}")
        if not (s00 > 0 and s11 > 0 and _scaled_determinant(s00, s01, s10, s11) > 0):
            raise ValueError("cov must be positive definite (positive variances and determinant)")
        return self


def _scaled_determinant(s00: float, s01: float, s10: float, s11: float) -> float:
    """det of D·S·D with D = diag(2^−a, 2^−b) bringing both variances near 1: the sign of det S.

    Scaling by powers of two is exact, so the sign is that of the plain s00·s11 − s01·s10 wherever
    that neither overflows nor underflows; at variances like 1e−200 or 1e200 it still is right.
    """
    a, b = math.frexp(s00)[1] // 2, math.frexp(s11)[1] // 2
    return (math.ldexp(s00, -2 * a) * math.ldexp(s11, -2 * b)
            - math.ldexp(s01, -(a + b)) * math.ldexp(s10, -(a + b)))


class PriorConfig(StrictModel):
    """Priors of the initial crack length (m) and the Paris constants (log10 C, m).

    The Paris constants take either independent normals (``log10_c`` and ``m``)
    or one joint normal block (``paris``), not both.
    """

    crack_m: CrackPrior
    log10_c: NormalPrior | None = None
    m: NormalPrior | None = None
    paris: JointNormalPrior | None = None

    @model_validator(mode="after")
    def _one_form(self) -> "PriorConfig":
        self.check_one_form()
        return self

    @model_validator(mode="after")
    def _means_in_support(self, info: ValidationInfo) -> "PriorConfig":
        """Each Paris mean inside its support, refused at its own field (a new configuration only)."""
        if stored(info):
            return self
        given: list[tuple[tuple[str | int, ...], str, float]] = []
        if self.paris is not None:
            given += [(("paris", "mean", j), name, self.paris.mean[j]) for j, name in enumerate(("log10_c", "m"))]
        for name in ("log10_c", "m"):
            prior = getattr(self, name)
            if prior is not None:
                given.append(((name, "mean"), name, prior.mean))
        for loc, name, mean in given:
            lo, hi = PARAMETER_BOUNDS[name]
            if not lo <= mean <= hi:
                raise field_error(type(self).__name__, loc, f"{mean} is outside the support [{lo}, {hi}] of {name}",
                                  mean)
        return self

    def check_one_form(self) -> None:
        """ValueError unless the Paris constants take exactly one form, joint or independent."""
        independent = (self.log10_c is not None, self.m is not None)
        if self.paris is not None:
            if any(independent):
                raise ValueError("give either paris (joint) or log10_c and m (independent), not both")
        elif not all(independent):
            raise ValueError("give log10_c and m (independent normals) or paris (a joint normal block)")

    def independent(self) -> tuple[NormalPrior, NormalPrior]:
        """The independent normals of (log10 C, m); only for a prior without a joint ``paris`` block."""
        if self.log10_c is None or self.m is None:
            raise ValueError("the Paris constants take a joint prior (paris), not independent normals")
        return self.log10_c, self.m

    def paris_mean(self) -> tuple[float, float]:
        """Prior mean of (log10 C, m), whichever form the prior takes."""
        if self.paris is not None:
            return float(self.paris.mean[0]), float(self.paris.mean[1])
        log10_c, m = self.independent()
        return float(log10_c.mean), float(m.mean)

    def paris_cov(self) -> list[list[float]]:
        """Prior covariance of (log10 C, m) (diagonal for independent normals)."""
        if self.paris is not None:
            return [[float(v) for v in row] for row in self.paris.cov]
        log10_c, m = self.independent()
        return [[float(log10_c.sd) ** 2, 0.0], [0.0, float(m.sd) ** 2]]

    def paris_free(self) -> tuple[bool, bool]:
        """Which of (log10 C, m) are free (prior sd > 0); a fixed one never moves."""
        cov = self.paris_cov()
        return cov[0][0] > 0.0, cov[1][1] > 0.0


class RateCorrectionConfig(StrictModel):
    """A model-form correction g of the log growth rate, da/dN = C·e^{u + g(a)}·ΔK^m (SPEC §6).

    g is piecewise linear through (``knots_m[j]``, ``values[j]``), in the crack length
    (``variable: "crack"``) or in its logarithm (``"log_crack"``), and constant outside the
    knots (the value of the nearest end knot).  Knots strictly increasing, positive and
    finite; as many values as knots; at least two.  A fleet fit supplies it
    (docs/fleets.md, "Model-form correction").
    """

    knots_m: Annotated[list[Length], Field(min_length=2, max_length=64)]
    values: Annotated[list[Number], Field(min_length=2, max_length=64)]
    variable: Literal["crack", "log_crack"] = "crack"

    @model_validator(mode="after")
    def _knots(self) -> "RateCorrectionConfig":
        if len(self.values) != len(self.knots_m):
            raise ValueError(f"give one value per knot ({len(self.knots_m)} knots, {len(self.values)} values)")
        if any(b <= a for a, b in pairwise(self.knots_m)):
            raise ValueError("knots_m must increase strictly")
        if any(abs(v) > 10.0 for v in self.values):
            raise ValueError("values must lie in [-10, 10] (a factor e^10 on the growth rate at most)")
        return self


class ModelConfig(StrictModel):
    """The Paris-law degradation model of one component (SPEC §3)."""

    geometry: GeometryConfig
    load: LoadConfig
    stress_ratio: Annotated[float, Field(ge=0, lt=1, strict=True, allow_inf_nan=False)] = 0.0
    critical_crack_m: Length | None = None
    fracture_toughness_mpa_sqrt_m: Toughness | None = None
    prior: PriorConfig
    process_noise: LogSd = 0.05
    reference_cycles: ReferenceCycles = 1000.0
    measurement_noise_m: NoiseSd
    likelihood: LikelihoodName = "gaussian"
    #: Largest crack reading (m) this component can plausibly show; a larger one is refused,
    #: like one at or beyond the geometry's upper validity limit (docs/estimation.md).
    max_plausible_m: Length | None = None
    #: Shared model-form correction g(a) of the log growth rate (SPEC §6); None: the plain Paris law.
    rate_correction: RateCorrectionConfig | None = None

    @model_validator(mode="after")
    def _consistent(self) -> "ModelConfig":
        if (self.critical_crack_m is None) == (self.fracture_toughness_mpa_sqrt_m is None):
            raise ValueError(
                "give exactly one of critical_crack_m or fracture_toughness_mpa_sqrt_m"
            )
        if self.geometry.type == "ct" and self.load.delta_p_n is None:
            raise ValueError("geometry 'ct' takes its load as delta_p_n")
        if self.geometry.type == "infinite_plate" and self.load.delta_sigma_mpa is None:
            raise ValueError("geometry 'infinite_plate' takes its load as delta_sigma_mpa")
        if self.prior.crack_m.mean <= 0:
            raise ValueError("prior.crack_m.mean must be a positive length")
        return self

    @model_validator(mode="after")
    def _failure_beyond_the_initial_crack(self, info: ValidationInfo) -> "ModelConfig":
        """The initial crack below the failure crack and the geometry's limit (a new configuration only).

        Otherwise the component is born failed: every particle at or past a_crit, a RUL of 0
        whatever the readings say.  Refused at the field that sets the failure crack.
        """
        if stored(info):
            return self
        a0 = self.prior.crack_m.mean
        title = type(self).__name__
        if self.critical_crack_m is not None and self.critical_crack_m <= a0:
            raise field_error(title, ("critical_crack_m",), f"the critical crack ({self.critical_crack_m} m) must "
                              f"be longer than the initial crack prior.crack_m.mean ({a0} m)", self.critical_crack_m)
        geometry = make_geometry(self)
        if a0 >= geometry.upper_limit_m:
            raise field_error(title, ("prior", "crack_m", "mean"), f"the initial crack ({a0} m) must be shorter "
                              f"than the geometry's {geometry.upper_limit_m:g} m limit", a0)
        if self.fracture_toughness_mpa_sqrt_m is not None:
            try:
                a_crit = critical_crack_length(self, geometry)
            except ValueError as exc:
                raise field_error(title, ("fracture_toughness_mpa_sqrt_m",), str(exc),
                                  self.fracture_toughness_mpa_sqrt_m) from None
            if a_crit <= a0:
                raise field_error(title, ("fracture_toughness_mpa_sqrt_m",),
                                  f"fracture_toughness_mpa_sqrt_m gives a critical crack of {a_crit:.6g} m, not longer "
                                  f"than the initial crack prior.crack_m.mean ({a0} m)",
                                  self.fracture_toughness_mpa_sqrt_m)
        return self


class EMConfig(StrictModel):
    """Recursive EM for the coupling disturbance (SPEC §4.1)."""

    forgetting: Fraction = 0.95
    learning_rate: LearningRate = 0.05
    iterations: Annotated[int, Field(ge=1, le=10_000, strict=True)] = 50
    #: σ of the Gaussian prior on û in the M-step; None: the disturbance scale σ_u. Set apart from
    #: σ_u, ``coupling_aware`` keeps its estimate of a sustained coupling bias (and its WOA) where
    #: the particles' disturbance has no fluctuation (σ_u = 0, e.g. a fleet that shows none).
    prior_scale: PositiveLogSd | None = None


class WOAConfig(StrictModel):
    """Whale-optimisation particle migration (SPEC §4.2)."""

    iterations: Annotated[int, Field(ge=1, le=100, strict=True)] = 5
    window: Annotated[int, Field(ge=1, le=50, strict=True)] = 3
    worst_fraction: Fraction = 0.3
    #: Migrate only when the ESS of the cloud weighted by its window fitness is below this
    #: fraction of N (1 = at every measurement); see docs/estimation.md "WOA trigger".
    trigger_ess: Fraction = 0.5


#: A positive log-rate size or scale (at most 10).
LogRate = Annotated[float, Field(gt=0, le=10, strict=True, allow_inf_nan=False)]


class ShiftConfig(StrictModel):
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


class EstimatorConfig(StrictModel):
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


DEFAULT_N_PARTICLES = 5000
DEFAULT_DISTURBANCE_SCALE = 0.1

#: Methods that carry a disturbance u (SPEC §4): a fleet member copies the fit's disturbance
#: settings, and a new component gets a memory, only for these.
DISTURBANCE_METHODS = ("pf_upi", "coupling_aware")

#: Memory of a new component's disturbance, in reference gaps ΔN_ref
#: (docs/estimation.md "A disturbance memory without a fleet").
NEW_COMPONENT_MEMORY_REFERENCES = 10.0


#: The version of the creation defaults a new component is stored with (docs/estimation.md,
#: "Defaults by version"). A change of a default the engine or the creation fills in (a field's
#: default, a creation default of :func:`new_component_estimator`) takes a new version; a stored
#: component keeps the values resolved when it was created, so it replays as it did.
DEFAULTS_VERSION = 2
#: The model's settings whose absence means a default behaviour: stored as explicit nulls, so that a
#: later default for one of them cannot reach a component stored without it.
_MODEL_OPTIONAL_SETTINGS = ("max_plausible_m", "rate_correction")


def resolved_model(model: ModelConfig) -> dict[str, Any]:
    """The model as a component stores it (SPEC §3): every setting written in, its defaults resolved,
    and the settings whose absence means a default stated as null (the independent prior's ``paris``
    too)."""
    out = model.model_dump(mode="json", exclude_none=True)
    for key in _MODEL_OPTIONAL_SETTINGS:
        out.setdefault(key, None)
    out["prior"].setdefault("paris", None)
    return out


#: Settings a component resolves into fields of its own (``n_particles``, ``disturbance_scale``): its
#: estimator keeps them only as they were asked for, so a rebuild makes the estimator it was created as.
_COMPONENT_FIELDS = ("n_particles", "disturbance_scale")


def resolved_estimator(estimator: EstimatorConfig) -> dict[str, Any]:
    """The estimator as a component stores it (SPEC §4): every setting, nulls included (a null is a
    choice: no disturbance memory, the EM's prior at σ_u). The particle count and disturbance scale
    are resolved into the component's own fields and appear here only when they were given; the
    engine-only ``shift`` only when it is on."""
    out = estimator.stored_dump()
    for key in _COMPONENT_FIELDS:
        if out.get(key) is None:
            out.pop(key, None)
    return out


#: The undeclared-shift option a new ``coupling_aware`` component with independent priors gets from
#: version 2 on, and the gate a new component's jump mode gets (docs/estimation.md "Undeclared shifts":
#: measured on the synthetic steps and the real data with independent and fleet priors).
NEW_COMPONENT_SHIFT: dict[str, Any] = {"jump_gate": 1.0, "jump_probability": 0.1}
SHIFT_METHODS = ("coupling_aware",)


def new_component_estimator(estimator: EstimatorConfig, model: ModelConfig) -> EstimatorConfig:
    """The estimator a component is created with: ``estimator`` with its creation defaults written in.

    A new component of a method with a disturbance (``pf_upi``, ``coupling_aware``) that does not
    say otherwise gets a disturbance memory of ``NEW_COMPONENT_MEMORY_REFERENCES`` · ΔN_ref cycles:
    SPEC §6's mean-reverting disturbance, whose memory does not follow the inspection cadence.
    The memory is written into the stored configuration rather than made the engine's default:
    a component stored without one keeps the random walk of ``pf_upi`` or the per-reading decay
    of ``coupling_aware`` (SPEC §4), and so do its replays.  An explicit
    ``"disturbance_memory_cycles": null`` keeps those dynamics for a new component too.

    Likewise (version 2) a new ``coupling_aware`` component with independent priors of the Paris
    constants that does not mention ``shift`` gets the undeclared-shift option with the gated jumps of
    :data:`NEW_COMPONENT_SHIFT`, and a jump-mode ``shift`` given without ``jump_gate`` or
    ``jump_probability`` gets those; ``"shift": null`` keeps it off.  A component whose constants take
    a joint prior (``prior.paris``: what a fleet member gets) is not given the option unasked: its
    disturbance was fitted to the fleet's own variation, and a level on top of it cost accuracy late
    in life on the real data (docs/estimation.md "Undeclared shifts").  The engine's own defaults (no
    gate) stay those a component stored before had.
    """
    update: dict[str, Any] = {}
    fields = estimator.model_fields_set
    if estimator.method in DISTURBANCE_METHODS and "disturbance_memory_cycles" not in fields:
        update["disturbance_memory_cycles"] = NEW_COMPONENT_MEMORY_REFERENCES * model.reference_cycles
    shift = estimator.shift
    if shift is None and "shift" not in fields and estimator.method in SHIFT_METHODS and model.prior.paris is None:
        update["shift"] = ShiftConfig(**NEW_COMPONENT_SHIFT)
    elif shift is not None and shift.mode == "jump":
        unset = {k: v for k, v in NEW_COMPONENT_SHIFT.items() if k not in shift.model_fields_set}
        if unset:
            update["shift"] = shift.model_copy(update=unset)
    return estimator.model_copy(update=update) if update else estimator
