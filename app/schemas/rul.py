"""Schemas of the remaining useful life of a component and of the series system (SPEC §4.3, §7.4)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class RulStats(BaseModel):
    mean: float | None = None
    median: float | None = None
    sd: float | None = None
    quantiles: dict[str, float | None]


class FailureProbability(BaseModel):
    horizon_cycles: float | None = None
    p: float | None = None


class ReliabilityPoint(BaseModel):
    cycles: float
    r: float


class Histogram(BaseModel):
    edges: list[float]
    counts: list[float]


class AssumedSpectrumEntry(BaseModel):
    share: float
    load: dict[str, float]


class AssumedDutyBlock(BaseModel):
    """One block of the duty a RUL assumed (SPEC §7.4): ``cycles`` (null: until failure) at a
    ``load`` or a ``spectrum``."""

    cycles: float | None = None
    load: dict[str, float] | None = None
    spectrum: list[AssumedSpectrumEntry] | None = None


class RulBlock(BaseModel):
    """RUL summary (SPEC §4.3) of one component or of the series system, counted from the clock
    ``as_of_cycles`` (SPEC §7.4) under ``assumed_duty`` (a component's; the series system's when one
    duty was given for all)."""

    model_config = ConfigDict(extra="allow")

    cycles_now: float | None = None
    as_of_cycles: float | None = None
    assumed_duty: list[AssumedDutyBlock] | None = None
    rul_cycles: RulStats
    censored_fraction: float
    eol_cycles: RulStats
    failure_probability: FailureProbability
    reliability: list[ReliabilityPoint]
    histogram: Histogram


class ComponentRul(RulBlock):
    id: str
    life: int = Field(1, description="The component's life the answer is for (SPEC §8.2).")


class AssetRul(BaseModel):
    asset_id: str
    components: list[ComponentRul]
    system: RulBlock
