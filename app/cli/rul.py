"""``resonance rul ASSET [--duty FILE.json]``: the remaining useful life of each component and of the
whole, from each component's clock, under the duty the service assumes or a planned one (docs/rul.md,
docs/duty.md)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.cli.common import EXIT_OK, Commands, Out, UsageError, describe_duty, load_json, num
from app.client import ResonanceClient

DEFAULT_QUANTILES = "0.05,0.5,0.95"
#: what a ``--duty`` file may hold besides ``future_duty`` (the body of POST /forecasts)
FORECAST_OPTIONS = ("quantiles", "horizon_cycles", "component", "mode")

DUTY_HELP = """\
With --duty the RUL is a forecast (POST /v1/assets/{id}/forecasts, which stores nothing) under
the planned future duty in FILE.json: a list of blocks, or an object with "future_duty" (the
body of the forecast; its quantiles, horizon_cycles, component and mode are used unless given
as options). A block is {"cycles": n, "load": {...}} or {"cycles": n, "spectrum": [...]}; only
the last may omit cycles (it runs until failure). Example:

  [{"cycles": 10000, "load": {"delta_p_n": 13200}},
   {"spectrum": [{"share": 0.8, "load": {"delta_p_n": 12000}},
                 {"share": 0.2, "load": {"delta_p_n": 15000}}]}]

Every answer is counted from each component's clock (as_of_cycles: its last reading or later
load record) and says the duty it assumed; without --duty, each component's latest load until
failure (docs/duty.md)."""


def register(cmd: Commands) -> None:
    rul = cmd.add("rul", "remaining useful life of an asset's components and of the whole", read_rul,
                  epilog=DUTY_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    rul.add_argument("asset_id", metavar="ASSET")
    rul.add_argument("--component")
    rul.add_argument("--quantiles", help=f"comma-separated, in (0, 1) (default {DEFAULT_QUANTILES})")
    rul.add_argument("--horizon", type=float, dest="horizon_cycles", metavar="CYCLES",
                     help="also the probability of failing within this many cycles; lives beyond it are censored")
    rul.add_argument("--mode", choices=["quadrature", "stochastic"])
    rul.add_argument("--duty", type=Path, metavar="FILE.json",
                     help="forecast under this planned future duty instead (see below)")


def read_duty(path: Path) -> tuple[list[Any], dict[str, Any]]:
    """The future duty of a ``--duty`` file, and the forecast's options it names."""
    data = load_json(path)
    options: dict[str, Any] = {}
    if isinstance(data, dict):
        if "future_duty" not in data:
            raise UsageError(f"{path} must hold a list of duty blocks, or an object with future_duty")
        unknown = sorted(set(data) - {"future_duty", *FORECAST_OPTIONS})
        if unknown:
            raise UsageError(f"{path}: unknown member(s) {', '.join(unknown)}; an object holds future_duty "
                             f"and optionally {', '.join(FORECAST_OPTIONS)}")
        options = {k: v for k, v in data.items() if k != "future_duty"}
        data = data["future_duty"]
    if not isinstance(data, list) or not data or not all(isinstance(b, dict) for b in data):
        raise UsageError(f'{path}: the future duty is a non-empty list of blocks (JSON objects), e.g. '
                         '[{"cycles": 10000, "load": {"delta_p_n": 13200}}, {"load": {"delta_p_n": 12000}}]')
    return data, options


def _quantiles(text: str) -> list[float]:
    try:
        return [float(q) for q in text.split(",")]
    except ValueError:
        raise UsageError(f"--quantiles: {text!r} is not a comma-separated list of numbers") from None


def read_rul(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    if args.duty is None:
        r = client.read_asset_rul(args.asset_id, args.component, args.quantiles, args.horizon_cycles, args.mode)
        title = f"remaining useful life of {r.asset_id} (cycles)"
    else:
        duty, given = read_duty(args.duty)
        quantiles = args.quantiles if args.quantiles is not None else given.get("quantiles")
        r = client.post_forecast(
            args.asset_id, duty,
            quantiles=_quantiles(quantiles) if isinstance(quantiles, str) else quantiles,
            horizon_cycles=args.horizon_cycles if args.horizon_cycles is not None else given.get("horizon_cycles"),
            component=args.component if args.component is not None else given.get("component"),
            mode=args.mode if args.mode is not None else given.get("mode"))
        title = f"remaining useful life of {r.asset_id} under the planned duty of {args.duty.name} (cycles)"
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
    # a renewed component's answer is for its current life (SPEC §8.2): say which when any was renewed
    lives = {c.id: c.life or 1 for c in r.components}
    renewed = any(life > 1 for life in lives.values())
    cols = ["component", *(["life"] if renewed else []), "clock (cycles)", "RUL median", mean_col,
            *[f"q{q}" for q in qs], "censored"]
    if horizon is not None:
        cols.append(f"P(fail ≤ {num(horizon)})")
    rows = []
    for name, b in blocks:
        # the clock: the cycles the RUL counts from (as_of_cycles; cycles_now before SPEC §7)
        clock = b.as_of_cycles if b.as_of_cycles is not None else b.cycles_now
        life = [str(lives[name]) if name in lives else "–"] if renewed else []
        row = [name, *life, num(clock), num(b.rul_cycles.median), num(b.rul_cycles.mean),
               *[num(b.rul_cycles.quantiles.get(q)) for q in qs], f"{b.censored_fraction:.3f}"]
        if horizon is not None:
            row.append(num(b.failure_probability.p, 3))
        rows.append(row)
    o.table(title, cols, rows)
    if censored:
        within = f"within {num(horizon)} cycles" if horizon is not None else "within the forecast's horizon"
        o.line(f"¹ mean of the lives that end {within} only (the censored fraction is left out); "
               "the median and quantiles are over every life")
    _assumed_duty(o, r)
    return EXIT_OK


def _assumed_duty(o: Out, r: Any) -> None:
    """The duty each component's RUL assumed (SPEC §7.4): one line when they all assumed the same."""
    duties = [(c.id, c.assumed_duty) for c in r.components if c.assumed_duty]
    if not duties and r.system.assumed_duty:
        duties = [("system", r.system.assumed_duty)]
    if not duties:
        return  # a service from before SPEC §7 states none
    texts = [(cid, describe_duty(duty)) for cid, duty in duties]
    if len({text for _, text in texts}) == 1:
        every = " (every component)" if len(r.components) > 1 else ""
        o.line(f"assumed duty{every}: {texts[0][1]}")
        return
    for cid, text in texts:
        o.line(f"assumed duty of {cid}: {text}")
