"""Schemas of the posterior history of a component: one row per applied measurement (SPEC §5)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from app.schemas.measurements import Treatment
from app.schemas.state import PosteriorSummary


class RateShift(BaseModel):
    """A detected undeclared change of growth rate (docs/estimation.md "Undeclared shifts")."""

    kind: Literal["rate_shift"] = "rate_shift"
    cycles: float = Field(description="The reading that detected it.")
    change_between_cycles: list[float] = Field(description="Where the change happened: between these cycles.")
    ratio: float = Field(description="The ratio of growth rates, new over old.")
    ratio_interval: list[float] = Field(description="Its 90 % interval.")
    direction: Literal["up", "down"]


class HistoryItem(PosteriorSummary):
    """The posterior summary stored after one applied measurement."""

    component: str
    seq: int
    cycles: float
    #: the clock the row was computed at: the posterior after its reading, at the reading's cycles
    as_of_cycles: float | None = None
    #: how the measurement was applied (see MeasurementPublic)
    treatment: Treatment = "normal"
    rate_shift: RateShift | None = Field(None, description="The undeclared change of growth rate this reading "
                                                           "detected (``estimator.shift`` on).")


class HistoryPublic(BaseModel):
    items: list[HistoryItem]
    total: int
