"""Print the coupling indices of a system definition as a Markdown table (SPEC §2).

Usage: ``python -m app.fram.report examples/steam_turbine.json``. Used to
regenerate the table in ``docs/steam_turbine.md``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from app.fram.analysis import analyse
from app.fram.definition import SystemDefinition
from app.fram.network import build_network

COLUMNS = ("degree", "entropy", "influence_centrality", "variability", "coupling_loss",
           "coupling_index", "betweenness", "pagerank")


def markdown_report(defn: SystemDefinition) -> str:
    """AHP summary plus one table row per unit, ranked columns as computed by :func:`analyse`."""
    g = build_network(defn)
    res: dict[str, Any] = analyse(defn, g)
    ahp = res["ahp"]
    names = {u.id: u for u in defn.units}
    out = [
        f"System `{defn.name}`: {g.number_of_nodes()} units, {g.number_of_edges()} couplings, "
        f"λ = {res['centrality']['lambda']:g}.",
        "",
        f"- AHP dimension weights: timing w_T = {ahp['dimension_weights']['timing']:.4f}, "
        f"precision w_P = {ahp['dimension_weights']['precision']:.4f} "
        f"(CR = {ahp['consistency_ratio']['dimensions']:.4f})",
        "- State severity ω (intact, tolerable, affected, failed): "
        + ", ".join(f"{x:.4f}" for x in ahp["state_severity"])
        + f" (CR = {ahp['consistency_ratio']['states']:.4f})",
        "",
        "| unit | name | component | " + " | ".join(COLUMNS) + " |",
        "|---|---|---|" + "---:|" * len(COLUMNS),
    ]
    for u in res["units"]:
        d = names[u["id"]]
        cells = [str(u["degree"])] + [f"{u[c]:.4f}" for c in COLUMNS[1:]]
        out.append(f"| {u['id']} | {d.name} | {d.component or ''} | " + " | ".join(cells) + " |")
    ranked = sorted(res["units"], key=lambda u: -u["coupling_loss"])
    out += ["", "Ranking by coupling loss degree: " + ", ".join(u["id"] for u in ranked) + "."]
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Command-line entry: one definition file in, Markdown on stdout."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m app.fram.report DEFINITION.json", file=sys.stderr)
        return 2
    defn = SystemDefinition.model_validate(json.loads(Path(args[0]).read_text(encoding="utf-8")))
    sys.stdout.write(markdown_report(defn))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
