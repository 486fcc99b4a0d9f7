"""Schemas of the fleets resource: fits of a population prior and the fleet list (SPEC §6).

The body of ``POST /v1/fleets/{name}/prior`` is the engine's own
:class:`~app.estimation.fleet.FleetSettings`; a fit's result fields are those of
``FleetFit.to_dict()``, passed through (unknown extra fields included).
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.estimation.fleet.settings import FleetSettings

#: The component-id characters, but not dots alone: "." and ".." are path segments that clients
#: normalise away, so a fleet of that name could not be reached at /v1/fleets/{name}/...
FLEET_NAME_PATTERN = r"^[A-Za-z0-9_.:-]*[A-Za-z0-9_:-][A-Za-z0-9_.:-]*$"
FleetName = Annotated[str, Field(min_length=1, max_length=64, pattern=FLEET_NAME_PATTERN)]
FitStatus = Literal["running", "succeeded", "failed"]
Matrix2 = list[list[float]]


class FleetMember(BaseModel):
    """One component whose stored measurements a fit was given."""

    key: str = Field(description='"<asset_id>/<component_id>", with "/life-<n>" for each life of a renewed '
                                 "component: every life is its own path (SPEC §8.2)")
    asset_id: str
    component_id: str
    n_measurements: int
    life: int = 1


class ComponentFitPublic(BaseModel):
    """The least-squares Paris constants of one member and their covariance."""

    model_config = ConfigDict(extra="allow")

    key: str
    n_measurements: int
    log10_c: float
    m: float
    cov: Matrix2


class DisturbanceTest(BaseModel):
    """Whether the fleet's readings support an OU disturbance (docs/fleets.md, section 3)."""

    model_config = ConfigDict(extra="allow")

    supported: bool = Field(description="Kept: the disturbance lowers the AIC; otherwise members get none.")
    fitted_scale: float = Field(description="The stationary sd τ the full model fitted, kept or not.")
    fitted_memory_cycles: float = Field(description="The memory 1/κ the full model fitted, kept or not.")
    log_likelihood_gain: float = Field(description="Restricted log-likelihood with it less without it.")
    parameters: int = Field(description="Parameters it adds (τ, memory); kept when the gain exceeds them.")
    criterion: str


class WithoutDisturbance(BaseModel):
    """What a member without a disturbance (``pf``, ``pf_mh``, ``resample_move``) copies instead."""

    model_config = ConfigDict(extra="allow")

    measurement_noise_m: float
    process_noise: float = Field(description="The increment noise that carries the fleet's persistent variability.")
    mean: list[float] | None = Field(
        default=None, description="[log10_c, m] of its prior; present when the fleet keeps a disturbance.")
    cov: Matrix2 | None = Field(
        default=None, description="Its predictive covariance: the population refitted with the members' path-fit "
                                  "covariances, crediting none of their spread to a disturbance.")
    population_cov: Matrix2 | None = None


class FleetNoise(BaseModel):
    """The fleet's noise levels, which a member created ``from_fleet`` copies."""

    model_config = ConfigDict(extra="allow")

    measurement_noise_m: float
    process_noise: float
    reference_cycles: float
    disturbance_scale: float = Field(description="0 when the readings support no disturbance.")
    disturbance_memory_cycles: float | None = None
    disturbance: DisturbanceTest | None = Field(
        default=None, description="The test of the disturbance; absent when the noise levels were not tuned.")
    without_disturbance: WithoutDisturbance | None = Field(
        default=None, description="The levels (and, with a kept disturbance, the prior) of a method without one; "
                                  "absent when the noise levels were not tuned.")


class FleetFitPublic(BaseModel):
    """A fleet fit: its provenance and status, and the fitted prior once it succeeded.

    ``n_components`` and ``n_measurements`` are the members and readings the fit
    used (those it was given while it runs or when it failed).
    """

    model_config = ConfigDict(extra="allow")

    id: str
    fleet: str
    status: FitStatus
    created_at: datetime
    finished_at: datetime | None = None
    settings: FleetSettings
    members: list[FleetMember]
    n_components: int
    n_measurements: int
    error: str | None = None
    mean: list[float] | None = Field(default=None, description="[log10_c, m]")
    cov: Matrix2 | None = Field(default=None, description="Predictive covariance of a new member.")
    population_cov: Matrix2 | None = None
    correlation: float | None = None
    per_component: list[ComponentFitPublic] | None = None
    excluded: list[dict[str, str]] | None = None
    noise: FleetNoise | None = None
    scores: list[dict] | None = None
    coverage_warn_below: float = Field(
        description="A stage of the check (scores) whose coverage_90 is below this is flagged: its intervals are "
                    "likely too narrow for a new member as well.")


class LatestFit(BaseModel):
    id: str
    finished_at: datetime | None = None


class FleetSummary(BaseModel):
    """One fleet of the caller's tenant with its member counts."""

    name: str
    n_assets: int
    n_components: int
    n_measurements: int
    latest_fit: LatestFit | None = None


class FleetsPublic(BaseModel):
    items: list[FleetSummary]
    total: int


class PriorSource(BaseModel):
    """Where a component's ``from_fleet`` prior was copied from."""

    fleet: str
    fit_id: str
    fitted_at: datetime | None = None
