"""Pydantic models of a FRAM system definition (the body of ``POST /v1/systems``, SPEC §2).

A definition lists coupling units, each with its six FRAM aspects (free-text
labels), its variability probabilities over the four condition states, and
optionally its subsystem and hardware component. Optional ``couplings`` refine
the label-implied network, ``aspect_weights`` set edge weights by the aspect an
edge enters, ``ahp`` holds the two judgement matrices and ``centrality`` the λ of
the influence centrality.

Everything checkable from the body alone is validated here with *field*
validators, so a 422 names the offending field. Checks that need the label
network (removing an edge that does not exist) live in
:func:`app.fram.network.build_network` (or :func:`app.fram.network.validate_definition`),
which the service runs once per stored system and hands on to the analysis.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, StringConstraints, ValidationInfo, field_validator, model_validator

from app.fram.ahp import CR_THRESHOLD, consistency_ratio, default_state_matrix, validate_judgement_matrix

ASPECTS: tuple[str, ...] = ("input", "output", "precondition", "resource", "time", "control")
INCOMING_ASPECTS: tuple[str, ...] = ("input", "precondition", "resource", "time", "control")
STATES: tuple[str, ...] = ("intact", "tolerable", "affected", "failed")
PROBABILITY_SUM_TOL = 1e-6

IncomingAspect = Literal["input", "precondition", "resource", "time", "control"]
Label = Annotated[str, StringConstraints(min_length=1, max_length=500)]
UnitId = Annotated[str, StringConstraints(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")]
Name = Annotated[str, StringConstraints(min_length=1, max_length=200)]
UnitWeight = Annotated[float, Field(gt=0, le=1)]


def _check_probability_vector(v: list[float], field: str) -> list[float]:
    if len(v) != len(STATES):
        raise ValueError(f"{field} must have exactly 4 probabilities ({', '.join(STATES)}), got {len(v)}")
    if not all(math.isfinite(p) for p in v):
        raise ValueError(f"{field} probabilities must be finite")
    if any(p < 0 for p in v):
        raise ValueError(f"{field} probabilities must be non-negative")
    total = math.fsum(v)
    if abs(total - 1.0) > PROBABILITY_SUM_TOL:
        raise ValueError(f"{field} probabilities must sum to 1 (within 1e-6), got {total:.9g}")
    return [float(p) for p in v]


class Variability(BaseModel):
    """Probabilities of the four condition states for timing and precision (SPEC §2.2).

    A unit that gives none is taken as fully intact: ``[1, 0, 0, 0]`` for both.
    """

    model_config = ConfigDict(extra="forbid")

    timing: list[float] = Field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])
    precision: list[float] = Field(default_factory=lambda: [1.0, 0.0, 0.0, 0.0])

    @field_validator("timing", "precision")
    @classmethod
    def _probabilities(cls, v: list[float], info: ValidationInfo) -> list[float]:
        return _check_probability_vector(v, str(info.field_name))


class UnitDefinition(BaseModel):
    """One coupling unit f_i with its six aspects (SPEC §2.1)."""

    model_config = ConfigDict(extra="forbid")

    id: UnitId
    name: Name
    subsystem: str | None = None
    component: str | None = None
    description: str | None = None
    metadata: dict[str, str] | None = None
    input: list[Label] = Field(default_factory=list)
    output: list[Label] = Field(default_factory=list)
    precondition: list[Label] = Field(default_factory=list)
    resource: list[Label] = Field(default_factory=list)
    time: list[Label] = Field(default_factory=list)
    control: list[Label] = Field(default_factory=list)
    variability: Variability = Field(default_factory=Variability)


class CouplingOverride(BaseModel):
    """Refinement of one edge source → target: add, remove or re-weight (SPEC §2.1)."""

    model_config = ConfigDict(extra="forbid")

    source: str
    target: str
    remove: bool = False
    weight: UnitWeight | None = None

    @model_validator(mode="after")
    def _consistent(self) -> "CouplingOverride":
        if self.source == self.target:
            raise ValueError(f"a coupling needs two different units, got {self.source!r} twice")
        if self.remove and self.weight is not None:
            raise ValueError("a coupling cannot both remove an edge and set its weight")
        return self


class AHPConfig(BaseModel):
    """Optional AHP judgement matrices (SPEC §2.2); absent ones take the defaults."""

    model_config = ConfigDict(extra="forbid")

    dimensions: list[list[float]] | None = None
    states: list[list[float]] | None = None

    @field_validator("dimensions")
    @classmethod
    def _dimensions(cls, v: list[list[float]] | None) -> list[list[float]] | None:
        if v is not None:
            validate_judgement_matrix(v, 2)
        return v

    @field_validator("states")
    @classmethod
    def _states(cls, v: list[list[float]] | None) -> list[list[float]] | None:
        if v is not None:
            validate_judgement_matrix(v, 4)
        return v


class CentralityConfig(BaseModel):
    """λ of the combined influence centrality (SPEC §2.3); JSON name ``lambda``."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True, serialize_by_alias=True)

    lambda_: float = Field(0.5, alias="lambda", ge=0, le=1)


class SystemDefinition(BaseModel):
    """A FRAM system: units, coupling overrides, aspect weights, AHP and centrality settings (SPEC §2).

    Field order matters: cross-field validators read earlier fields from ``info.data``.
    """

    model_config = ConfigDict(extra="forbid")

    name: Name
    description: str | None = None
    allow_inconsistent: bool = False
    units: list[UnitDefinition] = Field(min_length=1)
    couplings: list[CouplingOverride] = Field(default_factory=list)
    aspect_weights: dict[IncomingAspect, UnitWeight] | None = None
    ahp: AHPConfig = Field(default_factory=AHPConfig)
    centrality: CentralityConfig = Field(default_factory=CentralityConfig)

    @field_validator("units")
    @classmethod
    def _unique_ids(cls, v: list[UnitDefinition]) -> list[UnitDefinition]:
        seen: set[str] = set()
        for u in v:
            if u.id in seen:
                raise ValueError(f"duplicate unit id {u.id!r}")
            seen.add(u.id)
        return v

    @field_validator("couplings")
    @classmethod
    def _known_units(cls, v: list[CouplingOverride], info: ValidationInfo) -> list[CouplingOverride]:
        units = info.data.get("units")
        if units is None:  # units already failed; their error is reported instead
            return v
        ids = {u.id for u in units}
        for k, c in enumerate(v):
            for role in ("source", "target"):
                uid = getattr(c, role)
                if uid not in ids:
                    raise ValueError(f"coupling {k} names unknown unit {uid!r} as {role}")
        return v

    @field_validator("ahp")
    @classmethod
    def _consistent(cls, v: AHPConfig, info: ValidationInfo) -> AHPConfig:
        if info.data.get("allow_inconsistent", False):
            return v
        problems = []
        for label, matrix in (("dimensions", v.dimensions), ("states", v.states)):
            if matrix is None:
                continue
            cr = consistency_ratio(matrix)
            if cr > CR_THRESHOLD:
                problems.append(f"{label} matrix is inconsistent: CR = {cr:.4f} > {CR_THRESHOLD}")
        if problems:
            raise ValueError("; ".join(problems) + " (set allow_inconsistent to accept it)")
        return v

    def dimensions_matrix(self) -> list[list[float]]:
        """The timing-vs-precision matrix in force (given or the SPEC §2.2 default)."""
        return self.ahp.dimensions if self.ahp.dimensions is not None else [[1.0, 1.0], [1.0, 1.0]]

    def states_matrix(self) -> list[list[float]]:
        """The 4×4 state matrix in force (given or the SPEC §2.2 default a_ij = 2^(i−j))."""
        return self.ahp.states if self.ahp.states is not None else default_state_matrix().tolist()
