"""Schemas of the posterior state of a component and of an asset (SPEC §4, §7.4)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class Summary(BaseModel):
    mean: float
    sd: float
    q025: float
    q50: float
    q975: float


class MeanSd(BaseModel):
    mean: float
    sd: float


class Disturbance(BaseModel):
    u: float
    se: float | None = None


class PosteriorSummary(BaseModel):
    """What is kept after every measurement: the posterior of the crack and the
    Paris parameters, the disturbance, the ESS and the predicted (prior) crack."""

    crack_m: Summary
    log10_c: Summary
    m: Summary
    disturbance: Disturbance
    ess: float
    predicted_crack_m: MeanSd | None = None
    #: the update left the cloud degenerate and it was rejuvenated (docs/estimation.md "Bad readings")
    degenerate: bool = False
    life: int = Field(1, description="The component's life (1 until its first renewal, SPEC §8.2).")


class ComponentState(PosteriorSummary):
    """Posterior summary of one component (the engine's ``state()`` block): the posterior after the
    last reading, at ``cycles``; ``as_of_cycles`` is the component's clock, the latest cycle count
    known from readings or load records (SPEC §7.4)."""

    model_config = ConfigDict(extra="allow")

    id: str
    cycles: float
    as_of_cycles: float | None = None
    n_particles: int
    margin_m: Summary
    outside_validity: bool
    life_start_cycles: float = Field(0.0, description="Where the current life started (a renewal's cycles).")
    unit_removed: bool = Field(False, description="A revision of the system removed the unit the component is "
                                                  "bound to; it keeps its last settings (SPEC §8.1).")


class AssetState(BaseModel):
    asset_id: str
    components: list[ComponentState]
