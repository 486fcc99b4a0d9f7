"""Validated configuration of a component's degradation model, and the engine's strict base (SPEC §3).

A component is described by two objects, exactly as they appear in a component
of ``POST /v1/assets``: ``model`` (geometry, load, failure criterion, priors and
noise levels of the Paris-law degradation model, here) and ``estimator`` (the filter
method and its tuning, :mod:`app.estimation.estimator_config`).  The same pydantic
models validate the HTTP request and the engine's ``Estimator.create`` arguments, so
the service and library users see identical rules and identical error locations.
The defaults a new component is created and stored with are in
:mod:`app.estimation.defaults`.
"""

from __future__ import annotations

import importlib
import math
import warnings
from itertools import pairwise
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, model_validator

from app.estimation.bounds import (
    PARAMETER_BOUNDS,
    ForceRange,
    Length,
    LengthSd,
    LogSd,
    NoiseSd,
    Number,
    ParisCovariance,
    ParisSd,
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


class StrictConfig(BaseModel):
    """The base of the engine's configuration models: it refuses unknown fields, so a misspelt key is an
    error, never silently ignored.

    Its numbers and booleans take the strict types of :mod:`app.estimation.bounds`: ``"700"`` is not
    a number and ``true`` is not 1, whether a body is read as JSON or as an already parsed object.
    The HTTP schemas have a base of their own with the same rule (:class:`app.schemas.base.StrictModel`):
    the engine imports nothing of the web layer above it.
    """

    model_config = ConfigDict(extra="forbid")


class GeometryConfig(StrictConfig):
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


class LoadConfig(StrictConfig):
    """Cyclic load range: a force range in newtons or a stress range in MPa."""

    delta_p_n: ForceRange | None = None
    delta_sigma_mpa: StressRange | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> "LoadConfig":
        if (self.delta_p_n is None) == (self.delta_sigma_mpa is None):
            raise ValueError("give exactly one of delta_p_n or delta_sigma_mpa")
        return self


class NormalPrior(StrictConfig):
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


class JointNormalPrior(StrictConfig):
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


class PriorConfig(StrictConfig):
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


class RateCorrectionConfig(StrictConfig):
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


class ModelConfig(StrictConfig):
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


#: Names this module held until the estimator's configuration and the creation defaults had modules of
#: their own: still importable from here, with a DeprecationWarning, for one release (CHANGELOG).
_MOVED = {
    **dict.fromkeys(("EstimatorConfig", "EMConfig", "WOAConfig", "ShiftConfig", "LogRate", "MethodName",
                     "ResamplerName", "OutlierPolicy"), "app.estimation.estimator_config"),
    **dict.fromkeys(("DEFAULTS_VERSION", "DEFAULT_N_PARTICLES", "DEFAULT_DISTURBANCE_SCALE", "DISTURBANCE_METHODS",
                     "NEW_COMPONENT_MEMORY_REFERENCES", "NEW_COMPONENT_SHIFT", "SHIFT_METHODS",
                     "new_component_estimator", "resolved_model", "resolved_estimator"), "app.estimation.defaults"),
}


def __getattr__(name: str) -> Any:
    """A name moved to :mod:`app.estimation.estimator_config` or :mod:`app.estimation.defaults`, with a warning.

    ``StrictModel`` is :class:`StrictConfig` now (the HTTP schemas' base is ``app.schemas.base.StrictModel``).
    """
    if name == "StrictModel":
        warnings.warn("app.estimation.config.StrictModel is app.estimation.config.StrictConfig now",
                      DeprecationWarning, stacklevel=2)
        return StrictConfig
    home = _MOVED.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(f"import {name} from {home}, not app.estimation.config", DeprecationWarning, stacklevel=2)
    return getattr(importlib.import_module(home), name)
