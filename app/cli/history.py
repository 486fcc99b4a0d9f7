"""``resonance history ASSET``: the posterior after each applied measurement (GET /v1/assets/{id}/history)."""

from __future__ import annotations

import argparse

from app.cli.common import EXIT_OK, Commands, Out, UsageError, checked_life, life_option, num
from app.client import ResonanceClient


def register(cmd: Commands) -> None:
    h = cmd.add("history", "the posterior after each applied measurement: crack, Paris constants, ESS", history)
    h.add_argument("asset_id", metavar="ASSET")
    h.add_argument("--component", help="only this component's rows")
    life_option(h)
    h.add_argument("--last", type=int, metavar="N", help="the last N rows (instead of --offset)")
    h.add_argument("--limit", type=int, default=100, help="rows to show (default 100)")
    h.add_argument("--offset", type=int, default=0, help="rows to skip from the first (default 0)")


def history(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    limit, offset, life = args.limit, args.offset, checked_life(args)
    if args.last is not None:
        if args.last < 1:
            raise UsageError("--last must be at least 1")
        total = client.read_asset_history(args.asset_id, args.component, limit=1, life=life).total
        limit, offset = args.last, max(0, total - args.last)
    page = client.read_asset_history(args.asset_id, args.component, limit, offset, life=life)
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"history of {args.asset_id}" + (f", life {life}" if life else "")
            + f" (rows {offset + 1 if page.items else offset}–{offset + len(page.items)} of {page.total})",
            ["seq", "component", "life", "cycles", "crack (m)", "sd (m)", "log10 C", "m", "ESS", "treatment"],
            [(h.seq, h.component, h.life, num(h.cycles), num(h.crack_m.mean, 5), num(h.crack_m.sd, 3),
              num(h.log10_c.mean), num(h.m.mean), num(h.ess),
              (h.treatment or "normal") + (", degenerate" if h.degenerate else "")) for h in page.items])
    return EXIT_OK
