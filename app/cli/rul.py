"""``resonance rul ASSET``: the remaining useful life of each component and of the whole (docs/rul.md)."""

from __future__ import annotations

import argparse

from app.cli.common import EXIT_OK, Commands, Out, num
from app.client import ResonanceClient


def register(cmd: Commands) -> None:
    rul = cmd.add("rul", "remaining useful life of an asset's components and of the whole", read_rul)
    rul.add_argument("asset_id", metavar="ASSET")
    rul.add_argument("--component")
    rul.add_argument("--quantiles", default="0.05,0.5,0.95", help="comma-separated, in (0, 1)")
    rul.add_argument("--horizon", type=float, dest="horizon_cycles", metavar="CYCLES",
                     help="also the probability of failing within this many cycles; lives beyond it are censored")
    rul.add_argument("--mode", choices=["quadrature", "stochastic"])


def read_rul(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    r = client.read_asset_rul(args.asset_id, args.component, args.quantiles, args.horizon_cycles, args.mode)
    if o.as_json:
        o.json(r)
        return EXIT_OK
    qs = list(r.system.rul_cycles.quantiles)
    blocks = [(c.id, c) for c in r.components] + [("system", r.system)]
    horizon = r.system.failure_probability.horizon_cycles
    # with censored lives the mean (and sd) are over the lives that end within the horizon only
    # (docs/rul.md, "Censoring semantics"): the column says so
    censored = any(b.censored_fraction > 0 for _, b in blocks)
    mean_col = "RUL mean" if not censored else "RUL mean¹"
    cols = ["component", "cycles now", "RUL median", mean_col, *[f"q{q}" for q in qs], "censored"]
    if horizon is not None:
        cols.append(f"P(fail ≤ {num(horizon)})")
    rows = []
    for name, b in blocks:
        row = [name, num(b.cycles_now), num(b.rul_cycles.median), num(b.rul_cycles.mean),
               *[num(b.rul_cycles.quantiles.get(q)) for q in qs], f"{b.censored_fraction:.3f}"]
        if horizon is not None:
            row.append(num(b.failure_probability.p, 3))
        rows.append(row)
    o.table(f"remaining useful life of {r.asset_id} (cycles)", cols, rows)
    if censored:
        within = f"within {num(horizon)} cycles" if horizon is not None else "within the forecast's horizon"
        o.line(f"¹ mean of the lives that end {within} only (the censored fraction is left out); "
               "the median and quantiles are over every life")
    return EXIT_OK
