"""Schemas of an asset's measurements: readings in, readings as stored, batch answers (SPEC §5)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import BaseModel, Field

from app.estimation.bounds import Cycles, Flag, NoiseSd, Reading
from app.schemas.assets import ComponentId
from app.schemas.base import StrictModel
from app.schemas.state import AssetState, ComponentState

MAX_BATCH = 5000
#: Largest measurement seq: the database's 64-bit integers.
MAX_SEQ = 2**63 - 1


class MeasurementIn(StrictModel):
    """One crack-length reading of one component at a cycle count (SPEC §5 rules).

    ``cycles``, ``value`` and ``sigma_m`` are bounded (:mod:`app.estimation.bounds`): at most
    1e12 cycles, a reading up to 1e6 (the guards refuse any beyond the geometry's limit), a
    noise sd in [1e-9, 1] m.
    """

    component: ComponentId
    cycles: Cycles
    value: Reading
    sigma_m: NoiseSd | None = None
    id: Annotated[str, Field(min_length=1, max_length=200)] | None = None
    timestamp: datetime | None = None
    #: apply the reading as it is, whatever the component's outlier policy (an impossible one is
    #: still refused); docs/estimation.md "Bad readings"
    force: Flag = False


class MeasurementBatch(StrictModel):
    measurements: Annotated[list[MeasurementIn], Field(min_length=1, max_length=MAX_BATCH)]


Treatment = Literal["normal", "robust", "forced"]


class MeasurementPublic(BaseModel):
    seq: int
    component: str
    cycles: float
    value: float
    sigma_m: float | None = None
    id: str | None = None
    timestamp: datetime | None = None
    received_at: datetime
    #: how it was applied: as it is, with the heavy-tailed likelihood (an outlier under the
    #: ``robust`` policy), or as it is on request (``force``)
    treatment: Treatment = "normal"
    #: when it was retracted (only listed with ``include_retracted=true``)
    retracted_at: datetime | None = None
    life: int = Field(1, description="The component's life the reading belongs to (SPEC §8.2).")


class MeasurementsPublic(BaseModel):
    items: list[MeasurementPublic]
    total: int


class MeasurementsApplied(BaseModel):
    """Answer to a JSON batch: how many were applied, how many were duplicates."""

    applied: int
    duplicates: int
    state: AssetState


class Estimate(BaseModel):
    """One streamed answer (NDJSON line or WebSocket message) per measurement."""

    component: str
    cycles: float
    applied: bool
    duplicate: bool
    state: ComponentState
