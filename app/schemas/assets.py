"""Schemas of the assets resource: an asset and its components, in and out (SPEC §5).

The ``model`` and ``estimator`` objects of a component are the engine's own
configuration models (:mod:`app.estimation.config`), so the HTTP API and the
library validate them identically; a ``model`` may instead name a fleet whose
fit supplies its prior and noise levels (:class:`~app.schemas.component_model.ModelIn`,
SPEC §6).
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import BaseModel, Field, field_validator

from app.estimation.estimator_config import EstimatorConfig, MethodName
from app.schemas.base import StrictModel
from app.schemas.component_model import ModelIn
from app.schemas.fleets import FleetName, PriorSource

#: A component's id within its asset.
ComponentId = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")]
#: An asset label: a short word of letters, digits and ``_ . : -`` (``test-record`` marks a run-to-failure
#: test record, docs/ui.md).
AssetLabel = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.:-]*$")]
#: Most labels an asset carries.
MAX_LABELS = 32
#: The label of a run-to-failure test record (used to fit a fleet, not in service).
TEST_RECORD_LABEL = "test-record"
#: Largest seed: 2^53 − 1, the largest integer a JSON number keeps exactly in every client
#: (JavaScript and jq read numbers as doubles), so a seed copied from an answer is the seed.
MAX_SEED = 2**53 - 1


def distinct_labels(value: list[str]) -> list[str]:
    """``value`` sorted; ValueError naming a label given twice."""
    if len(set(value)) != len(value):
        twice = sorted({v for v in value if value.count(v) > 1})
        raise ValueError(f"duplicate label {twice[0]!r}")
    return sorted(value)


class ComponentCreate(StrictModel):
    """A monitored component: optionally bound to a unit of the asset's system.

    ``fleet`` overrides the asset's label; without either, a component whose
    prior is ``from_fleet`` joins that fleet (SPEC §6).
    """

    id: ComponentId
    unit_id: str | None = Field(default=None, max_length=64)
    fleet: FleetName | None = None
    model: ModelIn
    estimator: EstimatorConfig = Field(default_factory=EstimatorConfig)


class AssetCreate(StrictModel):
    """Body of ``POST /v1/assets``."""

    name: Annotated[str, Field(min_length=1, max_length=200)]
    system_id: str | None = Field(default=None, max_length=36)
    particle_budget: Annotated[int, Field(ge=100, le=10_000_000, strict=True)] | None = None
    seed: Annotated[int, Field(ge=0, le=MAX_SEED, strict=True)] | None = None
    fleet: FleetName | None = Field(default=None, description="Fleet label of its components (SPEC §6).")
    labels: Annotated[list[AssetLabel], Field(max_length=MAX_LABELS, json_schema_extra={"uniqueItems": True},
                                              description=(
        "The asset's labels, each at most once: ``test-record`` marks a run-to-failure test record, which "
        "the dashboard's overview hides by default (docs/ui.md)."))] = Field(default_factory=list)
    components: Annotated[list[ComponentCreate], Field(min_length=1, max_length=64)]

    @field_validator("labels")
    @classmethod
    def _unique_labels(cls, value: list[str]) -> list[str]:
        return distinct_labels(value)

    @field_validator("components")
    @classmethod
    def _unique_components(cls, value: list[ComponentCreate]) -> list[ComponentCreate]:
        seen: set[str] = set()
        for component in value:
            if component.id in seen:
                raise ValueError(f"duplicate component id {component.id!r}")
            seen.add(component.id)
        return value


class AssetChange(StrictModel):
    """Body of ``PATCH /v1/assets/{id}``: the asset's labels, in place of those it has (``[]`` removes them
    all). Its estimator sessions, version and figures are unchanged."""

    labels: Annotated[list[AssetLabel], Field(max_length=MAX_LABELS, json_schema_extra={"uniqueItems": True},
                                              description=(
        "The asset's labels from now on, each at most once (``test-record``: a run-to-failure test record)."))]

    @field_validator("labels")
    @classmethod
    def _unique_labels(cls, value: list[str]) -> list[str]:
        return distinct_labels(value)


class InitialSettings(BaseModel):
    n_particles: int
    disturbance_scale: float
    unit_id: str | None


class ComponentPublic(BaseModel):
    """A component as stored: ``model`` and ``estimator`` are the resolved ones, every setting the
    engine uses written in with the defaults of ``defaults_version`` (a ``from_fleet`` prior copied
    in, ``prior_source`` saying from which fit)."""

    id: str
    unit_id: str | None
    n_particles: int
    disturbance_scale: float
    method: MethodName
    fleet: str | None = None
    model: dict[str, Any]
    estimator: dict[str, Any]
    defaults_version: int = Field(description="The version of the creation defaults ``model`` and ``estimator`` "
                                              "were resolved with (docs/estimation.md, \"Defaults by version\"); "
                                              "a later change of a default reaches new components only.")
    prior_source: PriorSource | None = None
    unit_removed: bool = Field(False, description="A revision of the system removed the unit the component is "
                                                  "bound to; it keeps its last settings (SPEC §8.1).")
    initial: InitialSettings | None = Field(None, description="The particle count, disturbance scale and unit the "
                                                              "component was created with, once a reconfiguration "
                                                              "changed them (``n_particles``, "
                                                              "``disturbance_scale`` and ``unit_id`` are the "
                                                              "current ones); null while unchanged.")
    rebuilt_on_other_platform: bool = Field(
        description="The session was rebuilt from its records because its stored snapshot was made on "
                    "another platform (numpy build, SIMD kernels or machine): its numbers are this "
                    "platform's, equally valid, not the same bits as before (docs/sessions.md, "
                    "\"Determinism\").")


class AssetPublic(BaseModel):
    id: str
    name: str
    system_id: str | None = None
    particle_budget: int | None = None
    seed: int
    fleet: str | None = None
    labels: list[str] = Field(description="The asset's labels, sorted.")
    created_at: datetime
    components: list[ComponentPublic]


class AssetsPublic(BaseModel):
    items: list[AssetPublic]
    total: int
