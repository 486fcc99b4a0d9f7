"""Schemas of the systems resource (SPEC §2, §5).

``SystemCreate`` is the FRAM definition itself (:class:`app.fram.definition.SystemDefinition`);
the public shapes below are fixed by the API contract.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, Field

from app.fram.definition import SystemDefinition

SystemCreate = SystemDefinition


class DimensionWeights(BaseModel):
    timing: float
    precision: float


class ConsistencyRatios(BaseModel):
    dimensions: float
    states: float


class AHPPublic(BaseModel):
    """AHP results: dimension weights w_T, w_P, state severity ω and both CRs (SPEC §2.2)."""

    dimension_weights: DimensionWeights
    state_severity: list[float] = Field(min_length=4, max_length=4)
    consistency_ratio: ConsistencyRatios


class UnitCoupling(BaseModel):
    """Per-unit indices of SPEC §2.3 (betweenness and PageRank for information)."""

    id: str
    degree: int
    entropy: float
    influence_centrality: float
    variability: float
    coupling_loss: float
    coupling_index: float
    betweenness: float
    pagerank: float


class CouplingPublic(BaseModel):
    """The coupling body: AHP weights and every unit's indices."""

    ahp: AHPPublic
    units: list[UnitCoupling]


class SystemCreated(BaseModel):
    """Answer to ``POST /v1/systems``."""

    id: str
    name: str
    units: int
    couplings: int
    coupling: CouplingPublic


class SystemImported(SystemCreated):
    """Answer to ``POST /v1/systems/import``: what was filled in is listed in ``defaulted``."""

    defaulted: list[str]


class SystemSummary(BaseModel):
    id: str
    name: str
    description: str | None = None
    units: int
    couplings: int
    created_at: datetime
    revision: int = Field(description="The revision described (the current one unless ?revision= asked for "
                                      "another; SPEC §8.1).")


class SystemPublic(SystemSummary):
    """A stored system with its definition and computed indices."""

    coupling: CouplingPublic
    definition: dict[str, Any]


class SystemsPublic(BaseModel):
    items: list[SystemSummary]
    total: int


class GraphNode(BaseModel):
    id: str
    name: str
    subsystem: str | None = None
    component: str | None = None


class GraphEdge(BaseModel):
    source: str
    target: str
    weight: float
    labels: list[str]
    aspects: list[str]


class GraphPublic(BaseModel):
    """The coupling network as node-link JSON."""

    nodes: list[GraphNode]
    edges: list[GraphEdge]


class AllocationPublic(BaseModel):
    """Particle counts per monitored unit (SPEC §2.4); they sum to ``budget``."""

    budget: int
    allocation: dict[str, int]
