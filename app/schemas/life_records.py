"""Schemas of a component's life records: renewals and reconfigurations (SPEC §8; docs/reconfiguration.md)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import BaseModel, Field

from app.estimation.bounds import Cycles
from app.estimation.config import CrackPrior
from app.schemas.base import StrictModel
from app.schemas.state import ComponentState

Note = Annotated[str, Field(max_length=500)]


class RenewalCreate(StrictModel):
    """A repair or replacement at ``cycles``: the component's current life ends and the next starts
    from a fresh crack drawn from ``crack_m`` (SPEC §8.2). After a ``repair`` the Paris constants keep
    their posterior (same part, same material); after a ``replace`` they are drawn from the component's
    prior (a ``from_fleet`` component's: the fleet fit it was created with)."""

    cycles: Cycles
    kind: Literal["repair", "replace"]
    crack_m: CrackPrior = Field(description="The crack after the renewal (m): normal, truncated to a > 0.")
    note: Note | None = None


class Change(BaseModel):
    before: float | None
    after: float | None


class LifeRecordPublic(BaseModel):
    """A stored life record: a renewal (``kind``, ``crack_m``, ``note`` of the renewal in ``renewal``) or a
    reconfiguration (``n_particles``, ``disturbance_scale`` before and after, and what caused it)."""

    record_id: int
    component: str
    kind: Literal["renewal", "reconfiguration"]
    cycles: float = Field(description="Where the record acts: a renewal's cycles, a reconfiguration's clock "
                                      "(``as_of_cycles``) when it was made.")
    life: int = Field(description="The life the component is in from this record on (1 before any renewal).")
    after_cycles: float | None = Field(description="The component's last reading the record follows in its log "
                                                   "(null: it precedes every reading).")
    created_at: datetime
    renewal: Literal["repair", "replace"] | None = None
    crack_m: CrackPrior | None = None
    note: str | None = None
    n_particles: Change | None = None
    disturbance_scale: Change | None = None
    cause: Literal["revision", "rebinding"] | None = None
    system_id: str | None = None
    revision: int | None = None
    unit_id: str | None = None


class LifeRecordsPublic(BaseModel):
    items: list[LifeRecordPublic]
    total: int


class RenewalStored(BaseModel):
    """Answer to a renewal: the record (a duplicate of one stored says so) and the component's state."""

    record: LifeRecordPublic
    duplicate: bool
    state: ComponentState


class ComponentPatch(StrictModel):
    """Rebind a component to another unit (SPEC §8.1): it takes that unit's coupling-aware particle count
    and disturbance scale from its clock on, as a revision does, and so do the asset's other coupled
    components, whose share of the budget moves. ``unit_id`` null unbinds it. With ``system_id`` the
    asset moves to that system: allowed while no other component of the asset is bound to a unit."""

    unit_id: Annotated[str, Field(min_length=1, max_length=64)] | None
    system_id: Annotated[str, Field(min_length=1, max_length=36)] | None = None


class Reidentified(BaseModel):
    """What a revision or a rebinding did to one bound component (SPEC §8.1)."""

    asset_id: str
    component: str
    unit_id: str | None
    n_particles: Change
    disturbance_scale: Change
    kept: bool = Field(description="An explicit ``estimator.n_particles`` won over the allocation.")
    unit_removed: bool = Field(description="The revision removed the component's unit; it keeps its last settings.")


class ComponentRebound(BaseModel):
    """Answer to a rebinding: every bound component of the asset, and the component's state."""

    reidentified: list[Reidentified]
    state: ComponentState
