"""Schemas of system revisions (SPEC §8.1): ``PUT /v1/systems/{id}``, the import as a revision,
and ``GET /v1/systems/{id}/revisions``.

The ``changes`` of a revision are :func:`app.fram.revision_diff.revision_changes`, typed here.
"""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, Field

from app.fram.revision_diff import REFERENCE_PARTICLES_PER_UNIT
from app.schemas.systems import CouplingPublic, GraphEdge

UnitStatus = Literal["added", "removed", "edited", "unchanged"]
UnitQuantity = Literal["coupling_loss", "relative_disturbance", "allocation"]


class ValueChange(BaseModel):
    """A number before and after the revision; null where it has none (a unit added or removed)."""

    before: float | None
    after: float | None


class CountChange(BaseModel):
    """A count before and after the revision; null where it has none (a unit added or removed)."""

    before: int | None
    after: int | None


class UnitChanges(BaseModel):
    """Units added, removed or edited (ids in definition order; removed ones in the earlier
    revision's order). ``edited_fields`` names, per edited unit, the fields of its definition that
    differ (``input``, ``variability``, ``component``, ...)."""

    added: list[str]
    removed: list[str]
    edited: list[str]
    edited_fields: dict[str, list[str]]


class CouplingEdgeChange(BaseModel):
    """A coupling present in both revisions whose weight, shared labels or aspects differ."""

    source: str
    target: str
    before: GraphEdge
    after: GraphEdge


class CouplingChanges(BaseModel):
    """Couplings (edges ``source → target`` as ``GET /v1/systems/{id}/graph`` describes them:
    weight, shared labels, aspects of the target they enter) added, removed or changed."""

    added: list[GraphEdge]
    removed: list[GraphEdge]
    changed: list[CouplingEdgeChange]


class UnitDelta(BaseModel):
    """One unit of either revision: how its definition changed and its indices before and after."""

    id: str
    status: UnitStatus = Field(description="How the unit's own definition changed.")
    coupling_loss: ValueChange = Field(description="CL_i (SPEC §2.3).")
    relative_disturbance: ValueChange = Field(
        description="CL_i / max_k CL_k over the revision's units (SPEC §2.4): the disturbance prior "
                    "scale of a monitored unit relative to σ_u, when every unit is monitored.")
    allocation: CountChange = Field(
        description=f"The unit's particles when a reference budget of {REFERENCE_PARTICLES_PER_UNIT} × "
                    "(number of units of the revision) is split over all its units by coupling loss "
                    "(SPEC §2.4). It shows how the revision moves particles between units; a bound "
                    "component's own count follows from its asset's budget and monitored units.")
    changed: list[UnitQuantity] = Field(
        description="The quantities that differ between the revisions (empty: the unit is unchanged).")


class RevisionChanges(BaseModel):
    """What changed from the previous revision (SPEC §8.1)."""

    summary: str = Field(description='One line, e.g. "2 units edited, 1 coupling removed".')
    units: UnitChanges
    couplings: CouplingChanges
    system_fields: list[str] = Field(
        description="Fields of the definition other than units that differ (name, couplings, ahp, ...).")
    per_unit: list[UnitDelta] = Field(description="Every unit of either revision: the later's order, then "
                                                  "the removed ones.")
    reference_particles_per_unit: int = Field(
        description="Particles per unit of the reference budget behind each unit's allocation.")


class ComponentReidentified(BaseModel):
    """A component bound to a unit of the revised system, and the settings it takes from its
    current cycles on (SPEC §8.1)."""

    asset_id: str
    component: str
    unit_id: str
    n_particles: CountChange
    disturbance_scale: ValueChange
    kept: bool = Field(description="The component's explicit settings won over the revision's.")
    unit_removed: bool = Field(description="The revision removed the unit; the component keeps its last settings.")


class SystemRevised(BaseModel):
    """Answer to ``PUT /v1/systems/{id}``: the new revision with its recomputed indices."""

    id: str
    name: str
    revision: int
    units: int
    couplings: int
    coupling: CouplingPublic
    changes: RevisionChanges
    reidentified: list[ComponentReidentified]


class SystemRevisedImported(SystemRevised):
    """Answer to ``POST /v1/systems/import?system_id=``: the revision, and what was filled in."""

    defaulted: list[str]


class SystemRevisionSummary(BaseModel):
    """One revision of a system; ``changes`` is null for revision 1."""

    revision: int
    created_at: datetime
    units: int
    couplings: int
    summary: str
    changes: RevisionChanges | None


class SystemRevisionsPublic(BaseModel):
    """A page of a system's revisions, newest first."""

    items: list[SystemRevisionSummary]
    total: int
