"""FRAM coupling domain (SPEC §2): definitions, network, AHP variability, centrality, allocation.

Pure domain code (numpy, networkx, pydantic only). Typical use::

    defn = SystemDefinition.model_validate(body)   # 422-level field errors
    graph = build_network(defn)                    # DefinitionError for network-level errors
    result = analyse(defn, graph)                  # the coupling body
    counts = allocate_particles(5000, ["f4", "f11"], coupling_losses(result))
"""

from app.fram.allocation import N_MIN_PARTICLES, allocate_particles, disturbance_scales
from app.fram.analysis import analyse, coupling_losses
from app.fram.definition import (
    ASPECTS,
    INCOMING_ASPECTS,
    AHPConfig,
    CentralityConfig,
    CouplingOverride,
    SystemDefinition,
    UnitDefinition,
    Variability,
)
from app.fram.errors import DefinitionError
from app.fram.graph_export import graph_dot, graph_graphml, graph_json
from app.fram.labels import normalise_label
from app.fram.network import build_network, validate_definition

__all__ = [
    "ASPECTS", "INCOMING_ASPECTS", "N_MIN_PARTICLES", "AHPConfig", "CentralityConfig", "CouplingOverride",
    "DefinitionError", "SystemDefinition", "UnitDefinition", "Variability", "allocate_particles", "analyse",
    "build_network", "coupling_losses", "disturbance_scales", "graph_dot", "graph_graphml", "graph_json",
    "normalise_label", "validate_definition",
]
