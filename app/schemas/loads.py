"""Schemas of a component's duty: load records, the future duty of a forecast, the assumed duty (SPEC §7).

A load is the engine's own :class:`~app.estimation.config.LoadConfig` (exactly one of
``delta_sigma_mpa`` and ``delta_p_n``), so a load record, a duty block and a component's
creation load are read alike. What fits the component (the kind its geometry takes, a spectrum's
shares summing to 1, only the last block open-ended) is checked by the engine
(:mod:`app.estimation.duty`) and answered as a 422 naming the field.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import BaseModel, Field, model_validator

from app.estimation.bounds import Cycles, Number
from app.estimation.config import LoadConfig
from app.estimation.duty import MAX_DUTY_BLOCKS, MAX_SPECTRUM_LOADS
from app.schemas.assets import ComponentId
from app.schemas.base import StrictModel
from app.schemas.measurements import MAX_BATCH
from app.schemas.state import AssetState

StressRatio = Annotated[float, Field(ge=0, lt=1, strict=True, allow_inf_nan=False)]
ClientId = Annotated[str, Field(min_length=1, max_length=200)]


class LoadRecordIn(StrictModel):
    """From ``cycles`` on, ``component`` runs at ``load`` (SPEC §7).

    A record at the load already holding only advances the component's clock (a usage report).
    ``stress_ratio`` (R, in [0, 1)) is kept with the record; the critical crack of a component with a
    fracture toughness is judged with its creation ratio. ``id`` makes a retried batch idempotent.
    """

    component: ComponentId
    cycles: Cycles
    load: LoadConfig
    stress_ratio: StressRatio | None = None
    id: ClientId | None = None


class LoadRecordsIn(StrictModel):
    loads: Annotated[list[LoadRecordIn], Field(min_length=1, max_length=MAX_BATCH)]


class LoadRecordPatch(StrictModel):
    """A change of one stored record: the fields given replace the stored ones."""

    cycles: Cycles | None = None
    load: LoadConfig | None = None
    stress_ratio: StressRatio | None = None

    @model_validator(mode="after")
    def _something(self) -> "LoadRecordPatch":
        if self.cycles is None and self.load is None and self.stress_ratio is None:
            raise ValueError("give at least one of cycles, load and stress_ratio")
        return self


class LoadRecordPublic(BaseModel):
    """A stored load record; ``record_id`` names it for ``PATCH`` and ``DELETE``."""

    record_id: int
    id: str | None = None
    component: str
    cycles: float
    load: dict[str, float]
    stress_ratio: float | None = None
    received_at: datetime


class LoadRecordsPublic(BaseModel):
    items: list[LoadRecordPublic]
    total: int


class LoadsApplied(BaseModel):
    """Answer to a change of load records: what was stored, which components were replayed (a record
    before their last reading), and every component's state at its clock (``as_of_cycles``)."""

    applied: int
    duplicates: int
    replayed: list[str]
    state: AssetState


class SpectrumEntry(StrictModel):
    share: Annotated[Number, Field(gt=0, le=1)]
    load: LoadConfig


class DutyBlockIn(StrictModel):
    """``cycles`` at one ``load`` or a ``spectrum`` of loads with cycle shares (SPEC §7.2, §7.4);
    only the last block may omit ``cycles`` (it then runs until failure)."""

    cycles: Annotated[Cycles, Field(gt=0)] | None = None
    load: LoadConfig | None = None
    spectrum: Annotated[list[SpectrumEntry], Field(min_length=1, max_length=MAX_SPECTRUM_LOADS)] | None = None


class ForecastIn(StrictModel):
    """A RUL under a planned future duty, from each component's clock; nothing is stored (SPEC §7.4)."""

    future_duty: Annotated[list[DutyBlockIn], Field(min_length=1, max_length=MAX_DUTY_BLOCKS)]
    quantiles: Annotated[list[Annotated[Number, Field(gt=0, lt=1)]], Field(min_length=1, max_length=99)] = [
        0.05, 0.5, 0.95]
    horizon_cycles: Annotated[Number, Field(gt=0, le=1e12)] | None = None
    component: ComponentId | None = None
    mode: Literal["quadrature", "stochastic"] = "quadrature"
