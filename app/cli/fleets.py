"""``resonance fleets list|show|fit``: fleets and their fitted priors (docs/fleets.md)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.cli.common import EXIT_OK, EXIT_REFUSED, EXIT_UNAVAILABLE, Commands, Out, load_object, num, paging, when
from app.client import ResonanceClient


def register(cmd: Commands) -> None:
    fleets = cmd.group("fleets", "fleets and their fitted priors")
    paging(cmd.add("list", "list the fleets with their member counts and latest fit", fleet_list, fleets))
    cmd.add("show", "the latest fit of a fleet: its prior, noise levels and check", fleet_show, fleets).add_argument(
        "name", metavar="FLEET")
    ff = cmd.add("fit", "fit a fleet's prior and noise levels from its stored readings", fleet_fit, fleets)
    ff.add_argument("name", metavar="FLEET")
    ff.add_argument("--settings", type=Path, metavar="SETTINGS_JSON",
                    help="JSON object of fit settings (as the body of POST /v1/fleets/{name}/prior)")
    ff.add_argument("--no-wait", action="store_true",
                    help="start the fit in the background and print its id without waiting")
    ff.add_argument("--timeout", type=float, default=600.0, metavar="SECONDS",
                    help="how long to follow a background fit (default 600)")


def fleet_list(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    page = client.list_fleets(args.limit, args.offset)
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"fleets ({len(page.items)} of {page.total})",
            ["fleet", "assets", "components", "measurements", "latest fit", "fitted"],
            [(f.name, f.n_assets, f.n_components, f.n_measurements, f.latest_fit.id if f.latest_fit else "",
              when(f.latest_fit.finished_at) if f.latest_fit else "") for f in page.items])
    return EXIT_OK


def fit_summary(o: Out, fit: Any) -> None:
    """A succeeded fit as a reliability engineer reads it: the prior, the noise levels, the check."""
    o.line(f"fleet {fit.fleet}: fit {fit.id}, {fit.n_components} components, {fit.n_measurements} measurements"
           + (f", finished {when(fit.finished_at)}" if fit.finished_at else ""))
    sd = [v ** 0.5 for v in (fit.cov[0][0], fit.cov[1][1])]
    corr = fit.cov[0][1] / (sd[0] * sd[1])
    o.table("prior of a new member (log10 C, m)", ["constant", "mean", "sd", "correlation"],
            [("log10 C", num(fit.mean[0], 5), num(sd[0], 3), num(corr, 3)),
             ("m", num(fit.mean[1], 5), num(sd[1], 3), "")])
    n = fit.noise
    memory = n.disturbance_memory_cycles
    rows = [("measurement noise σ_v (m)", num(n.measurement_noise_m, 4)),
            ("process noise σ_w", num(n.process_noise, 4)),
            ("disturbance sd τ", num(n.disturbance_scale, 4)),
            ("disturbance memory (cycles)", num(memory) if memory is not None else "–")]
    if n.disturbance is not None:
        d = n.disturbance
        rows.append(("disturbance kept", f"{'yes' if d.supported else 'no'}: log-likelihood gain "
                                         f"{num(d.log_likelihood_gain, 3)} for {d.parameters} parameters (AIC)"))
    plain = n.without_disturbance
    if plain is not None and n.disturbance_scale > 0.0:
        rows += [("without a disturbance (pf, pf_mh, resample_move): σ_v (m)", num(plain.measurement_noise_m, 4)),
                 ("without a disturbance: σ_w", num(plain.process_noise, 4))]
    o.table("noise levels", ["level", "value"], rows)
    # the threshold is the service's (the dashboard's fleet page reads the same field)
    warn = fit.coverage_warn_below
    low = [s["stage"] for s in fit.scores or [] if s.get("coverage_90", 1.0) < warn]
    if low:
        stages = ", ".join(f"{100 * f:.0f} %" for f in low)
        o.line(f"warning: the 90 % intervals covered fewer than {100 * warn:.0f} % of the checked members "
               f"at {stages} of life: a new member's are likely too narrow as well (more members, or longer "
               "records, help)")
    if fit.scores:
        o.table("check on its own members (relative to the true RUL)",
                ["stage of life", "members", "median |error|", "90 % coverage", "median width"],
                [(f"{100 * s['stage']:.0f} %", s.get("members"), num(s.get("median_relative_error"), 3),
                  num(s.get("coverage_90"), 3), num(s.get("median_relative_width"), 3)) for s in fit.scores])
    for e in fit.excluded or []:
        o.line(f"  left out {e.get('key')}: {e.get('reason')}")


def fleet_show(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    fit = client.read_fleet_prior(args.name)
    if o.as_json:
        o.json(fit)
    else:
        fit_summary(o, fit)
    return EXIT_OK


def fleet_fit(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    settings = None if args.settings is None else load_object(args.settings, "fit settings")
    fit = client.fit_fleet_prior(args.name, settings, wait=not args.no_wait)
    if fit.status == "running" and not args.no_wait:
        print(f"fit {fit.id} of fleet {fit.fleet} runs in the background; following it", file=o.err)
        try:
            fit = client.wait_for_fleet_fit(fit, timeout_s=args.timeout)
        except TimeoutError as exc:
            print(f"{exc}; read it later with: resonance fleets show {fit.fleet}", file=o.err)
            return EXIT_UNAVAILABLE
    if o.as_json:
        o.json(fit)
    elif fit.status == "running":
        o.line(fit.id)
    elif fit.status == "succeeded":
        fit_summary(o, fit)
    if fit.status == "failed":
        print(f"fit {fit.id} of fleet {fit.fleet} failed: {fit.error}", file=o.err)
        return EXIT_REFUSED
    return EXIT_OK
