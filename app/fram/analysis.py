"""End-to-end coupling analysis of a system definition (SPEC §2).

Builds the network, derives the AHP weights, computes each unit's variability,
centralities and coupling loss degree, and returns the body of
``GET /v1/systems/{id}/coupling`` as plain JSON-serialisable Python values.
"""

from __future__ import annotations

from typing import Any

import networkx as nx
import numpy as np

from app.fram.ahp import ahp_priority_vector, consistency_ratio
from app.fram.centrality import (
    betweenness,
    coupling_index,
    coupling_loss_degree,
    degree_centrality,
    influence_centrality,
    local_structure_entropy,
    pagerank,
)
from app.fram.definition import SystemDefinition
from app.fram.network import build_network
from app.fram.variability import variability


def analyse(defn: SystemDefinition, graph: nx.DiGraph | None = None) -> dict[str, Any]:
    """Coupling body: AHP weights and CRs, and per unit (definition order) every SPEC §2.3 index.

    ``graph`` is the definition's :func:`build_network` when the caller has it already (it is
    built here otherwise). Raises :class:`~app.fram.errors.DefinitionError` for network-level problems.
    """
    g = build_network(defn) if graph is None else graph
    dims = np.asarray(defn.dimensions_matrix(), dtype=float)
    states = np.asarray(defn.states_matrix(), dtype=float)
    w_t, w_p = (float(x) for x in ahp_priority_vector(dims))
    omega = ahp_priority_vector(states)

    ids = [u.id for u in defn.units]
    p_t = np.array([u.variability.timing for u in defn.units], dtype=float)
    p_p = np.array([u.variability.precision for u in defn.units], dtype=float)
    a = np.atleast_1d(variability(p_t, p_p, w_t, w_p, omega))

    lam = float(defn.centrality.lambda_)
    dc = degree_centrality(g)
    ent = local_structure_entropy(g, dc)
    ec = influence_centrality(dc, ent, lam)
    a_map = {uid: float(v) for uid, v in zip(ids, a, strict=True)}
    cl = coupling_loss_degree(ec, a_map)
    kappa = coupling_index(cl)
    btw = betweenness(g)
    pr = pagerank(g)

    units = [
        {
            "id": uid,
            "degree": int(dc[uid]),
            "entropy": float(ent[uid]),
            "influence_centrality": float(ec[uid]),
            "variability": a_map[uid],
            "coupling_loss": float(cl[uid]),
            "coupling_index": float(kappa[uid]),
            "betweenness": float(btw[uid]),
            "pagerank": float(pr[uid]),
        }
        for uid in ids
    ]
    return {
        "ahp": {
            "dimension_weights": {"timing": w_t, "precision": w_p},
            "state_severity": [float(x) for x in omega],
            "consistency_ratio": {
                "dimensions": float(consistency_ratio(dims)),
                "states": float(consistency_ratio(states)),
            },
        },
        "centrality": {"lambda": lam},
        "units": units,
    }


def coupling_losses(result: dict[str, Any]) -> dict[str, float]:
    """``{unit id: CL_i}`` from an :func:`analyse` result, the input of SPEC §2.4 allocation."""
    return {u["id"]: float(u["coupling_loss"]) for u in result["units"]}
