"""Schemas of the retraction and correction of a stored measurement, and their audit records (docs/sessions.md)."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, model_validator

from app.estimation.bounds import Flag, NoiseSd, Reading
from app.schemas.base import StrictModel
from app.schemas.measurements import MeasurementPublic, Treatment
from app.schemas.state import ComponentState


def _one_of_value_or_sigma(schema: dict[str, Any]) -> None:
    """The document says what the validator checks: value, sigma_m or both, neither null."""
    schema["anyOf"] = [{"required": ["value"]}, {"required": ["sigma_m"]}]
    for name in ("value", "sigma_m"):
        schema["properties"][name].pop("default", None)


class MeasurementCorrection(StrictModel):
    """A correction of a stored measurement: its value, its sigma_m, or both (docs/sessions.md)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=_one_of_value_or_sigma)

    # not nullable: leave a field out to keep it
    value: Reading = None  # type: ignore[assignment]
    sigma_m: NoiseSd = None  # type: ignore[assignment]
    #: apply the corrected value as it is, whatever the outlier policy (as for a new reading)
    force: Flag = False

    @model_validator(mode="after")
    def _something_to_change(self) -> "MeasurementCorrection":
        if self.value is None and self.sigma_m is None:
            raise ValueError("give value, sigma_m or both")
        return self


class StoredReading(BaseModel):
    value: float
    sigma_m: float | None = None
    treatment: Treatment


class MeasurementChangePublic(BaseModel):
    """The audit record of one retraction or correction."""

    id: int
    component: str
    seq: int
    action: Literal["retract", "correct"]
    before: StoredReading
    #: None for a retraction
    after: StoredReading | None = None
    #: the API key that asked, by name (``key-`` and 12 hex digits of its SHA-256; ``open`` without keys)
    key_name: str
    changed_at: datetime


class MeasurementChangesPublic(BaseModel):
    items: list[MeasurementChangePublic]
    total: int


class MeasurementChanged(BaseModel):
    """Answer to a retraction or correction: the measurement now, the audit record and the
    component's rebuilt state."""

    measurement: MeasurementPublic
    change: MeasurementChangePublic
    state: ComponentState
