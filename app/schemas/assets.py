"""Schemas of the assets resource: creation, measurements, state, RUL, history (SPEC §5).

The ``model`` and ``estimator`` objects of a component are the engine's own
configuration models (:mod:`app.estimation.config`), so the HTTP API and the
library validate them identically; a ``model`` may instead name a fleet whose
fit supplies its prior and noise levels (:class:`~app.schemas.component_model.ModelIn`,
SPEC §6).
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from app.estimation.bounds import Cycles, Flag, NoiseSd, Reading
from app.estimation.config import EstimatorConfig, MethodName, StrictModel
from app.schemas.component_model import ModelIn
from app.schemas.fleets import FleetName, PriorSource

ComponentId = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")]
MAX_BATCH = 5000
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
#: Largest measurement seq: the database's 64-bit integers.
MAX_SEQ = 2**63 - 1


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


class MeasurementsApplied(BaseModel):
    """Answer to a JSON batch: how many were applied, how many were duplicates."""

    applied: int
    duplicates: int
    state: AssetState


class MeasurementChanged(BaseModel):
    """Answer to a retraction or correction: the measurement now, the audit record and the
    component's rebuilt state."""

    measurement: MeasurementPublic
    change: MeasurementChangePublic
    state: ComponentState


class Estimate(BaseModel):
    """One streamed answer (NDJSON line or WebSocket message) per measurement."""

    component: str
    cycles: float
    applied: bool
    duplicate: bool
    state: ComponentState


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
