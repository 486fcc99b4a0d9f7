"""Guarding a session against bad readings (SPEC §3, §4; docs/estimation.md "Bad readings").

Inspection data has typos, unit slips and sensor glitches, and a particle filter
trusts every reading: one far outside the cloud gives all the weight to the one
particle nearest to it, and a crack never shrinks, so the session cannot
recover.  Three guards stand between a reading and the cloud.

1. *Impossible readings* are refused whatever the policy: a value at or beyond
   the geometry's upper validity limit (0.95 W for ``ct`` and ``mt``, 1 m for
   the plate), where the model counts the component as failed, or above the
   component's ``max_plausible_m``.
2. *Outliers*: the filter's predictive distribution of the measurement is the
   predicted crack (the cloud after the Paris transition, with the weights it
   carried into the step) plus the measurement noise, mean μ and sd
   s = √(sd_a² + sd_v² + (γ·Δ)² + ℓ²).  Δ is the growth predicted since the last
   reading, γ = 1, and ℓ the cloud's lag behind the last reading (|y_prev − its
   mean|): the filters' own spread of the prediction is too confident for a guard
   (on the Virkler panels the methods without a disturbance put genuine readings up
   to 22 of their sds away), so the predicted growth counts as uncertain by its own
   size, and a cloud that has fallen behind its data widens the band by how far
   (a filter that diverged must not refuse the data that would bring it back).
   A reading with |y − μ| > k·s (k = ``outlier_sigma``,
   8 by default) is refused under the ``reject`` policy, applied with the
   Student-t likelihood of SPEC §3 under ``robust`` (its tails are polynomial,
   so one reading cannot give one particle all the weight) and applied as it is
   under ``accept``.  A reading sent with ``force`` is applied as it is.
3. *Degenerate updates*: an update that leaves the effective sample size below
   1 % of N, or a parameter's spread below 1e-3 of its prior sd, is flagged and
   the cloud rejuvenated (:meth:`ParticleCloud.rejuvenate`), so later readings
   can still be learned from.

How a reading was applied — its *treatment*, ``normal``, ``robust`` or
``forced`` — is what a replay needs to give the same cloud again, so the
service stores it with the reading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from app.estimation.config import ModelConfig
from app.estimation.estimator_config import EstimatorConfig
from app.estimation.observation import STUDENT_T_DOF

#: How a reading was applied: as it is, with the heavy-tailed likelihood, or as it is on request.
TREATMENTS = ("normal", "robust", "forced")
#: An update whose ESS falls below this fraction of N is degenerate.
DEGENERATE_ESS_FRACTION = 0.01
#: A parameter whose spread falls below this fraction of its prior sd has collapsed.
DEGENERATE_SPREAD_FRACTION = 1e-3
#: Rejuvenation spreads the parameters by this fraction of their prior sd (and the crack by σ_v).
REJUVENATION_FRACTION = 0.1
#: The predicted growth since the last reading counts as uncertain by this fraction of itself
#: (the outlier rule's model-error term; the measurement behind the choice is in docs/estimation.md).
GROWTH_UNCERTAINTY = 1.0

Verdict = Literal["ok", "impossible", "outlier"]


@dataclass(frozen=True)
class ReadingCheck:
    """What the guards make of one reading before it is applied (all lengths in metres)."""

    cycles: float
    value: float
    verdict: Verdict
    message: str
    #: the limit an impossible reading reached, and which one
    limit_m: float | None = None
    limit_kind: str | None = None
    #: the predictive distribution of the measurement (None for an impossible reading)
    predicted_mean_m: float | None = None
    predicted_sd_m: float | None = None
    #: |y − μ| / s, and the k of the outlier rule
    sigmas: float | None = None
    outlier_sigma: float | None = None
    #: the parts of s: the predicted crack's sd, the measurement noise sd, the predicted growth,
    #: the cloud's lag behind the last reading
    crack_sd_m: float | None = None
    noise_sd_m: float | None = None
    growth_m: float | None = None
    lag_m: float | None = None

    @property
    def band_m(self) -> tuple[float, float] | None:
        """The band μ ± k·s of readings that pass the outlier rule."""
        if self.predicted_mean_m is None or self.predicted_sd_m is None or self.outlier_sigma is None:
            return None
        half = self.outlier_sigma * self.predicted_sd_m
        return self.predicted_mean_m - half, self.predicted_mean_m + half

    def as_dict(self) -> dict[str, Any]:
        """JSON-safe summary (the ``reading`` member of a refusal's problem document)."""
        out: dict[str, Any] = {"cycles": self.cycles, "value": self.value, "verdict": self.verdict}
        if self.limit_m is not None:
            out["limit_m"] = self.limit_m
            out["limit"] = self.limit_kind
        band = self.band_m
        if self.predicted_mean_m is not None and band is not None:
            low, high = band
            out["predicted"] = {"mean_m": self.predicted_mean_m, "sd_m": self.predicted_sd_m,
                                "low_m": low, "high_m": high, "outlier_sigma": self.outlier_sigma}
            out["sigmas"] = self.sigmas
        return out


class ReadingRefused(ValueError):
    """A reading the guards refuse; ``check`` says why.  Nothing of the session changed."""

    def __init__(self, check: ReadingCheck) -> None:
        super().__init__(check.message)
        self.check = check


def _metres(x: float) -> str:
    return f"{x:.6g} m"


def impossible(model_cfg: ModelConfig, upper_limit_m: float, cycles: float, value: float) -> ReadingCheck | None:
    """The refusal of a reading at or beyond the component's limits, or None (guard 1)."""
    geometry = model_cfg.geometry.type
    limits = [(upper_limit_m, "the infinite plate's" if geometry == "infinite_plate" else "the specimen's", True)]
    if model_cfg.max_plausible_m is not None:
        limits.append((float(model_cfg.max_plausible_m), "the component's max_plausible_m of", False))
    for limit, whose, inclusive in limits:
        if value > limit or (inclusive and value == limit):
            verb = "exceeds" if value > limit else "reaches"
            message = f"{_metres(value)} {verb} {whose} {_metres(limit)} limit; values are in metres"
            kind = "geometry" if inclusive else "max_plausible_m"
            return ReadingCheck(cycles, value, "impossible", message, limit_m=limit, limit_kind=kind)
    return None


def measurement_sd(sigma: float, likelihood: str) -> float:
    """The sd of the measurement noise: σ, or σ·√(ν/(ν − 2)) for the Student-t scale σ (SPEC §3)."""
    if likelihood == "student_t":
        return sigma * math.sqrt(STUDENT_T_DOF / (STUDENT_T_DOF - 2.0))
    return sigma


def predictive_sd(crack_sd: float, noise_sd: float, growth: float, lag: float) -> float:
    """s = √(sd_a² + sd_v² + (γ·Δ)² + ℓ²): the predicted crack's spread, the measurement noise,
    the model error of the growth Δ predicted since the last reading (γ = GROWTH_UNCERTAINTY) and
    the cloud's lag ℓ behind the last reading."""
    return math.sqrt(crack_sd * crack_sd + noise_sd * noise_sd + (GROWTH_UNCERTAINTY * growth) ** 2 + lag * lag)


def outlier_check(cycles: float, value: float, sigma: float, predicted: tuple[float, float], growth: float,
                  lag: float, model_cfg: ModelConfig, estimator_cfg: EstimatorConfig) -> ReadingCheck:
    """Guard 2: the reading against the predictive band μ ± k·s of the measurement.

    ``predicted`` is the predicted crack (mean, sd), ``growth`` the predicted mean growth since
    the last reading (0 for the first), ``lag`` |last reading − the cloud's mean| before the step.
    """
    mean, crack_sd = predicted
    noise_sd = measurement_sd(sigma, model_cfg.likelihood)
    sd = predictive_sd(crack_sd, noise_sd, growth, lag)
    k = float(estimator_cfg.outlier_sigma)
    z = abs(value - mean) / sd
    verdict: Verdict = "ok" if z <= k else "outlier"
    if verdict == "ok":
        message = "the reading agrees with the prediction"
    else:
        message = (f"{_metres(value)} at cycles {cycles:g} is {z:.3g} predictive sds from the predicted "
                   f"{_metres(mean)} (readings within {k:g} sds, {_metres(mean - k * sd)} to "
                   f"{_metres(mean + k * sd)}, pass); values are in metres. Check the reading, or send it "
                   f"with \"force\": true to apply it as it is")
    return ReadingCheck(cycles, value, verdict, message, predicted_mean_m=mean, predicted_sd_m=sd, sigmas=z,
                        outlier_sigma=k, crack_sd_m=crack_sd, noise_sd_m=noise_sd, growth_m=growth, lag_m=lag)


class OutlierGate:
    """Decides, once the step has predicted the crack, how the reading is applied (guard 2).

    Called by :meth:`Method.step` with the predicted crack (mean, sd), the predicted growth
    since the last reading and the cloud's lag behind it; returns whether
    the reading is applied with the heavy-tailed likelihood, or raises
    :class:`ReadingRefused` (the step then restores the cloud as it was).  With
    ``probe`` it records the check and always refuses: the cloud is left untouched.
    """

    def __init__(self, cycles: float, value: float, sigma: float, model_cfg: ModelConfig,
                 estimator_cfg: EstimatorConfig, probe: bool = False) -> None:
        self.cycles, self.value, self.sigma = cycles, value, sigma
        self.model_cfg, self.estimator_cfg = model_cfg, estimator_cfg
        self.probe = probe
        self.check: ReadingCheck | None = None
        self.treatment = "normal"

    def __call__(self, predicted: tuple[float, float], growth: float, lag: float) -> bool:
        self.check = outlier_check(self.cycles, self.value, self.sigma, predicted, growth, lag,
                                   self.model_cfg, self.estimator_cfg)
        if self.probe:
            raise ReadingRefused(self.check)
        if self.check.verdict == "ok":
            return False
        if self.estimator_cfg.outliers == "robust":
            self.treatment = "robust"
            return True
        raise ReadingRefused(self.check)
