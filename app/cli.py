"""The ``resonance`` command line: serve the API, and drive a running service (docs/client.md).

Commands: ``serve``; ``systems import|list|show|coupling|export``; ``assets
create|list|show|delete``; ``measurements push|list``; ``fleets list|show|fit``; ``rul``;
``replay``; ``openapi``; and
the older ``import-xfmv`` / ``export-xfmv`` (the same as ``systems import FILE.xfmv`` and
``systems export ID -o FILE``). ``--url`` and ``--key`` (before or after the command)
override ``RESONANCE_URL`` and ``RESONANCE_API_KEY``; ``--json`` prints the API's JSON
instead of tables.

Exit status: 0 done; 2 usage (a bad option, an unreadable or malformed file: nothing was
sent); 3 the service refused (a 4xx; its problem's title and detail on standard error);
4 the service could not be reached, or failed (a 5xx).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

import httpx
from pydantic import ValidationError

from app.client import (
    ResonanceClient,
    ResonanceConnectionError,
    ResonanceError,
    RetryPolicy,
)
from app.client._core import DEFAULT_URL, KEY_ENV, URL_ENV

EXIT_OK, EXIT_USAGE, EXIT_REFUSED, EXIT_UNAVAILABLE = 0, 2, 3, 4
#: Below this 90 % coverage of the fit's check, ``fleets show`` warns (as the dashboard's fleet page does).
COVERAGE_WARN = 0.8


class UsageError(Exception):
    """A local problem with the command (exit 2): nothing was sent."""


# --- the parser ------------------------------------------------------------------------------

def _common() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--url", default=argparse.SUPPRESS,
                        help=f"service base URL (default ${URL_ENV} or {DEFAULT_URL})")
    common.add_argument("--key", default=argparse.SUPPRESS,
                        help=f"API key, sent as a Bearer token (default ${KEY_ENV})")
    common.add_argument("--json", action="store_true", default=argparse.SUPPRESS,
                        help="print the API's JSON instead of a table")
    common.add_argument("--retries", type=int, default=argparse.SUPPRESS, metavar="N",
                        help="retries of a safe request after a connection error or a 503 (default 5)")
    return common


def build_parser() -> argparse.ArgumentParser:
    common = _common()
    parser = argparse.ArgumentParser(prog="resonance", parents=[common],
                                     description="Resonance prognostics service: serve it, or drive a running one.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def add(group: Any, name: str, help_: str, **kw: Any) -> argparse.ArgumentParser:
        return group.add_parser(name, help=help_, description=help_, parents=[common], **kw)

    serve = sub.add_parser("serve", help="migrate the database and serve the API",
                           description="Migrate the database (DATABASE_URL) to head and serve the API.")
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    serve.add_argument("--log-level", default="info",
                       choices=["critical", "error", "warning", "info", "debug", "trace"])
    serve.add_argument("--no-migrate", action="store_true", help="do not run the migrations first")

    systems = sub.add_parser("systems", help="FRAM systems").add_subparsers(dest="action", required=True,
                                                                            metavar="ACTION")
    imp = add(systems, "import", "store a system from a JSON definition or an .xfmv file")
    imp.add_argument("file", type=Path, metavar="FILE")
    imp.add_argument("--options", type=Path, metavar="OPTIONS_JSON",
                     help="(.xfmv only) JSON object with name, variability, components, ahp, ...")
    lst = add(systems, "list", "list the systems")
    _paging(lst)
    add(systems, "show", "show a system and its coupling indices").add_argument("system_id", metavar="SYSTEM")
    add(systems, "coupling", "AHP weights and per-unit coupling indices").add_argument("system_id",
                                                                                        metavar="SYSTEM")
    exp = add(systems, "export", "download a system as an .xfmv file")
    exp.add_argument("system_id", metavar="SYSTEM")
    exp.add_argument("-o", "--output", type=Path, metavar="FILE", help="where to write it (default: standard output)")

    assets = sub.add_parser("assets", help="assets").add_subparsers(dest="action", required=True, metavar="ACTION")
    add(assets, "create", "create an asset from a JSON body (as POST /v1/assets)").add_argument(
        "file", type=Path, metavar="FILE")
    _paging(add(assets, "list", "list the assets"))
    add(assets, "show", "show an asset, its components and their state").add_argument("asset_id", metavar="ASSET")
    add(assets, "delete", "delete an asset with its measurements").add_argument("asset_id", metavar="ASSET")

    meas = sub.add_parser("measurements", help="measurements").add_subparsers(dest="action", required=True,
                                                                             metavar="ACTION")
    push = add(meas, "push", "load a CSV or NDJSON file of readings into an asset (resumable)")
    push.add_argument("asset_id", metavar="ASSET")
    push.add_argument("file", type=Path, metavar="FILE")
    push.add_argument("--batch-size", type=int, default=500, help="readings per request (1-5000, default 500)")
    push.add_argument("--skip-refused", action="store_true",
                      help="leave out readings the service refuses as impossible or outliers, and go on")
    push.add_argument("--no-progress", action="store_true", help="no progress bar")
    ml = add(meas, "list", "list the stored measurements")
    ml.add_argument("asset_id", metavar="ASSET")
    ml.add_argument("--component")
    ml.add_argument("--include-retracted", action="store_true")
    _paging(ml, limit=100)

    fleets = sub.add_parser("fleets", help="fleets and their fitted priors").add_subparsers(
        dest="action", required=True, metavar="ACTION")
    _paging(add(fleets, "list", "list the fleets with their member counts and latest fit"))
    add(fleets, "show", "the latest fit of a fleet: its prior, noise levels and check").add_argument(
        "name", metavar="FLEET")
    ff = add(fleets, "fit", "fit a fleet's prior and noise levels from its stored readings")
    ff.add_argument("name", metavar="FLEET")
    ff.add_argument("--settings", type=Path, metavar="SETTINGS_JSON",
                    help="JSON object of fit settings (as the body of POST /v1/fleets/{name}/prior)")
    ff.add_argument("--no-wait", action="store_true",
                    help="start the fit in the background and print its id without waiting")
    ff.add_argument("--timeout", type=float, default=600.0, metavar="SECONDS",
                    help="how long to follow a background fit (default 600)")

    rul = add(sub, "rul", "remaining useful life of an asset's components and of the whole")
    rul.add_argument("asset_id", metavar="ASSET")
    rul.add_argument("--component")
    rul.add_argument("--quantiles", default="0.05,0.5,0.95", help="comma-separated, in (0, 1)")
    rul.add_argument("--horizon", type=float, dest="horizon_cycles", metavar="CYCLES")
    rul.add_argument("--mode", choices=["quadrature", "stochastic"])

    add(sub, "replay", "rebuild an asset's sessions from its stored measurements").add_argument(
        "asset_id", metavar="ASSET")
    oa = add(sub, "openapi", "print the service's OpenAPI document")
    oa.add_argument("--local", action="store_true", help="this installation's document, without a service")
    oa.add_argument("-o", "--output", type=Path, metavar="FILE")

    old_imp = add(sub, "import-xfmv", "store an .xfmv file as a system (as systems import)")
    old_imp.add_argument("file", type=Path, metavar="FILE")
    old_imp.add_argument("--options", type=Path, metavar="OPTIONS_JSON")
    old_exp = add(sub, "export-xfmv", "download a system as an .xfmv file (as systems export)")
    old_exp.add_argument("system_id", metavar="SYSTEM")
    old_exp.add_argument("-o", "--output", type=Path, required=True, metavar="FILE")
    return parser


def _paging(p: argparse.ArgumentParser, limit: int = 50) -> argparse.ArgumentParser:
    p.add_argument("--limit", type=int, default=limit)
    p.add_argument("--offset", type=int, default=0)
    return p


# --- output ------------------------------------------------------------------------------------

class Out:
    """Where a command writes: rich consoles on stdout and stderr, and whether to print JSON."""

    def __init__(self, out: TextIO, err: TextIO, as_json: bool) -> None:
        from rich.console import Console

        self.out, self.err, self.as_json = out, err, as_json
        tty = getattr(out, "isatty", lambda: False)()
        # a pipe or a file gets whole tables, not ones cut to 80 columns
        self.console = Console(file=out, highlight=False, soft_wrap=False, width=None if tty else 200)

    def json(self, data: Any) -> None:
        if hasattr(data, "model_dump"):
            data = data.model_dump(mode="json")
        print(json.dumps(data, indent=2), file=self.out)

    def line(self, text: str) -> None:
        print(text, file=self.out)

    def table(self, title: str | None, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
        from rich.table import Table

        table = Table(title=title, title_justify="left")
        for i, col in enumerate(columns):
            table.add_column(col, justify="left" if i == 0 else "right")
        for row in rows:
            table.add_row(*["" if v is None else str(v) for v in row])
        self.console.print(table)


def _num(value: float | None, digits: int = 4) -> str:
    if value is None:
        return "–"
    if abs(value) >= 1000:
        return f"{value:,.0f}"
    return f"{value:.{digits}g}"


def _load_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path} is not valid JSON: {exc}") from None


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror}") from None


# --- the commands --------------------------------------------------------------------------------

def _system_import(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    is_xfmv = args.file.suffix.lower() == ".xfmv" or args.command == "import-xfmv"
    if is_xfmv:
        data = _read_bytes(args.file)
        options = None if args.options is None else _load_json(args.options)
        if options is not None and not isinstance(options, dict):
            raise UsageError(f"{args.options} must hold a JSON object")
        created: Any = client.import_system(data, options, filename=args.file.name)
    else:
        if getattr(args, "options", None) is not None:
            raise UsageError("--options is for .xfmv files; put the settings in the JSON definition")
        definition = _load_json(args.file)
        if not isinstance(definition, dict):
            raise UsageError(f"{args.file} must hold a JSON object (a FRAM system definition)")
        created = client.create_system(definition)
    if o.as_json or args.command == "import-xfmv":
        o.json(created)
    else:
        o.line(f"created system {created.id} ({created.name}): {created.units} units, {created.couplings} couplings")
        for note in getattr(created, "defaulted", []) or []:
            o.line(f"  defaulted: {note}")
    return EXIT_OK


def _system_list(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    page = client.list_systems(args.limit, args.offset)
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"systems ({len(page.items)} of {page.total})", ["id", "name", "units", "couplings", "created"],
            [(s.id, s.name, s.units, s.couplings, s.created_at.isoformat(timespec="seconds")) for s in page.items])
    return EXIT_OK


def _coupling_table(o: Out, coupling: Any) -> None:
    o.table("coupling per unit", ["unit", "degree", "entropy", "influence", "variability", "coupling loss",
                                  "coupling index"],
            [(u.id, u.degree, _num(u.entropy), _num(u.influence_centrality), _num(u.variability),
              _num(u.coupling_loss), _num(u.coupling_index)) for u in coupling.units])


def _system_show(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    s = client.read_system(args.system_id)
    if o.as_json:
        o.json(s)
        return EXIT_OK
    o.line(f"{s.name}  ({s.id})")
    if s.description:
        o.line(s.description)
    o.line(f"{s.units} units, {s.couplings} couplings, created {s.created_at.isoformat(timespec='seconds')}")
    _coupling_table(o, s.coupling)
    return EXIT_OK


def _system_coupling(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    cp = client.read_system_coupling(args.system_id)
    if o.as_json:
        o.json(cp)
        return EXIT_OK
    w, cr = cp.ahp.dimension_weights, cp.ahp.consistency_ratio
    o.line(f"AHP weights: timing {w.timing:.4f}, precision {w.precision:.4f}; "
           f"consistency ratios: dimensions {cr.dimensions:.4f}, states {cr.states:.4f}")
    _coupling_table(o, cp)
    return EXIT_OK


def _system_export(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    data = client.export_system(args.system_id)
    if args.output is None:
        if o.out is sys.stdout:
            sys.stdout.flush()
            sys.stdout.buffer.write(data)
        else:
            o.out.write(data.decode("utf-8"))
        return EXIT_OK
    try:
        args.output.write_bytes(data)
    except OSError as exc:
        raise UsageError(f"cannot write {args.output}: {exc.strerror}") from None
    o.line(f"wrote {len(data)} bytes to {args.output}")
    return EXIT_OK


def _asset_create(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    body = _load_json(args.file)
    if not isinstance(body, dict):
        raise UsageError(f"{args.file} must hold a JSON object (the body of POST /v1/assets)")
    asset = client.create_asset(body)
    if o.as_json:
        o.json(asset)
    else:
        o.line(asset.id)
    return EXIT_OK


def _asset_list(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    page = client.list_assets(args.limit, args.offset)
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"assets ({len(page.items)} of {page.total})", ["id", "name", "components", "fleet", "created"],
            [(a.id, a.name, ", ".join(c.id for c in a.components), a.fleet or "",
              a.created_at.isoformat(timespec="seconds")) for a in page.items])
    return EXIT_OK


def _state_table(o: Out, state: Any) -> None:
    o.table("state", ["component", "cycles", "crack (m)", "sd (m)", "log10 C", "m", "ESS", "particles"],
            [(c.id, _num(c.cycles), _num(c.crack_m.mean, 5), _num(c.crack_m.sd, 3), _num(c.log10_c.mean),
              _num(c.m.mean), _num(c.ess), c.n_particles) for c in state.components])


def _asset_show(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    asset = client.read_asset(args.asset_id)
    if o.as_json:
        o.json(asset)
        return EXIT_OK
    state = client.read_asset_state(args.asset_id)
    o.line(f"{asset.name}  ({asset.id})  seed {asset.seed}"
           + (f", system {asset.system_id}" if asset.system_id else "")
           + (f", fleet {asset.fleet}" if asset.fleet else ""))
    o.table("components", ["component", "method", "particles", "unit", "fleet"],
            [(c.id, c.method, c.n_particles, c.unit_id or "", c.fleet or "") for c in asset.components])
    _state_table(o, state)
    return EXIT_OK


def _asset_delete(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    client.delete_asset(args.asset_id)
    if o.as_json:
        o.json({"deleted": args.asset_id})
    else:
        o.line(f"deleted asset {args.asset_id}")
    return EXIT_OK


def _measurement_list(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    page = client.list_measurements(args.asset_id, args.component, args.include_retracted, args.limit, args.offset)
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"measurements ({len(page.items)} of {page.total})",
            ["seq", "component", "cycles", "value (m)", "sigma_m", "id", "treatment", "retracted"],
            [(m.seq, m.component, _num(m.cycles), repr(m.value), m.sigma_m or "", m.id or "", m.treatment,
              m.retracted_at.isoformat(timespec="seconds") if m.retracted_at else "") for m in page.items])
    return EXIT_OK


def _push(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        ProgressColumn,
        TextColumn,
        TimeElapsedColumn,
    )
    from rich.text import Text

    from app.client import push as pushing

    if not 1 <= args.batch_size <= 5000:
        raise UsageError("--batch-size must be between 1 and 5000")
    try:
        rows = pushing.read_rows(args.file)
    except pushing.FileError as exc:
        raise UsageError(f"{args.file}: {exc}") from None
    plan = pushing.plan(client, args.asset_id, rows)
    if plan.conflicts:
        print(f"{args.file} disagrees with what asset {args.asset_id} holds; nothing was sent:", file=o.err)
        for line in plan.conflicts[:20]:
            print(f"  {line}", file=o.err)
        if len(plan.conflicts) > 20:
            print(f"  … and {len(plan.conflicts) - 20} more", file=o.err)
        return EXIT_REFUSED

    class Rate(ProgressColumn):
        def render(self, task: Any) -> Text:
            speed = task.finished_speed or task.speed
            return Text(f"{speed:,.0f} meas/s" if speed else "– meas/s")

    progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), Rate(),
                        TextColumn("RUL median {task.fields[rul]}"), TimeElapsedColumn(),
                        console=Console(file=o.err), disable=args.no_progress)
    done = 0

    def on_batch(n: int, result: pushing.PushResult) -> None:
        nonlocal done
        done += n
        rul = "–" if result.rul_median is None else f"{result.rul_median:,.0f} cycles"
        progress.update(task, advance=n, rul=rul)

    if not plan.to_send:
        progress.disable = True
    try:
        with progress:
            task = progress.add_task(f"{args.asset_id[:8]}", total=len(plan.to_send), rul="–")
            result = pushing.push(client, args.asset_id, plan.to_send, batch_size=args.batch_size,
                                  skip_refused=args.skip_refused, on_batch=on_batch)
    except pushing.Refused as exc:
        where = f" (line {exc.line} of {args.file})" if exc.line is not None else ""
        print(exc.error.describe() + where, file=o.err)
        print(f"{done} of {len(plan.to_send)} readings were sent before; fix the file (or use --skip-refused) "
              "and run the same command again to go on", file=o.err)
        return EXIT_REFUSED if exc.error.status < 500 else EXIT_UNAVAILABLE
    except ResonanceConnectionError as exc:
        print(f"{exc}\n{done} of {len(plan.to_send)} readings were sent; run the same command again to go on",
              file=o.err)
        return EXIT_UNAVAILABLE
    except KeyboardInterrupt:
        print(f"interrupted after {done} of {len(plan.to_send)} readings; run the same command again to go on",
              file=o.err)
        return 130
    summary = {"asset_id": args.asset_id, "rows": len(rows), "sent": len(plan.to_send), "applied": result.applied,
               "duplicates": result.duplicates, "already_stored": plan.stored, "retracted": plan.retracted,
               "refused": [{"line": line, "detail": detail} for line, detail in result.refused],
               "rul_median_cycles": result.rul_median}
    if o.as_json:
        o.json(summary)
        return EXIT_OK
    o.line(f"{result.applied} applied, {result.duplicates} duplicates, {plan.stored} already stored"
           + (f", {plan.retracted} retracted (not sent)" if plan.retracted else "")
           + (f", {len(result.refused)} refused" if result.refused else "")
           + (f"; RUL median {result.rul_median:,.0f} cycles" if result.rul_median is not None else ""))
    for line_no, detail in result.refused:
        o.line(f"  refused line {line_no}: {detail}")
    return EXIT_OK


def _fleet_list(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    page = client.list_fleets(args.limit, args.offset)
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"fleets ({len(page.items)} of {page.total})",
            ["fleet", "assets", "components", "measurements", "latest fit", "fitted"],
            [(f.name, f.n_assets, f.n_components, f.n_measurements, f.latest_fit.id if f.latest_fit else "",
              f.latest_fit.finished_at.isoformat(timespec="seconds")
              if f.latest_fit and f.latest_fit.finished_at else "") for f in page.items])
    return EXIT_OK


def _fit_summary(o: Out, fit: Any) -> None:
    """A succeeded fit as a reliability engineer reads it: the prior, the noise levels, the check."""
    o.line(f"fleet {fit.fleet}: fit {fit.id}, {fit.n_components} components, {fit.n_measurements} measurements"
           + (f", finished {fit.finished_at.isoformat(timespec='seconds')}" if fit.finished_at else ""))
    sd = [v ** 0.5 for v in (fit.cov[0][0], fit.cov[1][1])]
    corr = fit.cov[0][1] / (sd[0] * sd[1])
    o.table("prior of a new member (log10 C, m)", ["constant", "mean", "sd", "correlation"],
            [("log10 C", _num(fit.mean[0], 5), _num(sd[0], 3), _num(corr, 3)),
             ("m", _num(fit.mean[1], 5), _num(sd[1], 3), "")])
    n = fit.noise
    memory = n.disturbance_memory_cycles
    rows = [("measurement noise σ_v (m)", _num(n.measurement_noise_m, 4)),
            ("process noise σ_w", _num(n.process_noise, 4)),
            ("disturbance sd τ", _num(n.disturbance_scale, 4)),
            ("disturbance memory (cycles)", _num(memory) if memory is not None else "–")]
    if n.disturbance is not None:
        d = n.disturbance
        rows.append(("disturbance kept", f"{'yes' if d.supported else 'no'}: log-likelihood gain "
                                         f"{_num(d.log_likelihood_gain, 3)} for {d.parameters} parameters (AIC)"))
    plain = n.without_disturbance
    if plain is not None and n.disturbance_scale > 0.0:
        rows += [("without a disturbance (pf, pf_mh, resample_move): σ_v (m)", _num(plain.measurement_noise_m, 4)),
                 ("without a disturbance: σ_w", _num(plain.process_noise, 4))]
    o.table("noise levels", ["level", "value"], rows)
    low = [s["stage"] for s in fit.scores or [] if s.get("coverage_90", 1.0) < COVERAGE_WARN]
    if low:
        stages = ", ".join(f"{100 * f:.0f} %" for f in low)
        o.line(f"warning: the 90 % intervals covered fewer than {100 * COVERAGE_WARN:.0f} % of the checked members "
               f"at {stages} of life: a new member's are likely too narrow as well (more members, or longer "
               "records, help)")
    if fit.scores:
        o.table("check on its own members (relative to the true RUL)",
                ["stage of life", "members", "median |error|", "90 % coverage", "median width"],
                [(f"{100 * s['stage']:.0f} %", s.get("members"), _num(s.get("median_relative_error"), 3),
                  _num(s.get("coverage_90"), 3), _num(s.get("median_relative_width"), 3)) for s in fit.scores])
    for e in fit.excluded or []:
        o.line(f"  left out {e.get('key')}: {e.get('reason')}")


def _fleet_show(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    fit = client.read_fleet_prior(args.name)
    if o.as_json:
        o.json(fit)
    else:
        _fit_summary(o, fit)
    return EXIT_OK


def _fleet_fit(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    settings = None if args.settings is None else _load_json(args.settings)
    if settings is not None and not isinstance(settings, dict):
        raise UsageError(f"{args.settings} must hold a JSON object (fit settings)")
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
        _fit_summary(o, fit)
    if fit.status == "failed":
        print(f"fit {fit.id} of fleet {fit.fleet} failed: {fit.error}", file=o.err)
        return EXIT_REFUSED
    return EXIT_OK


def _rul(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    r = client.read_asset_rul(args.asset_id, args.component, args.quantiles, args.horizon_cycles, args.mode)
    if o.as_json:
        o.json(r)
        return EXIT_OK
    qs = list(r.system.rul_cycles.quantiles)
    blocks = [(c.id, c) for c in r.components] + [("system", r.system)]
    horizon = r.system.failure_probability.horizon_cycles
    cols = ["component", "cycles now", "RUL median", "RUL mean", *[f"q{q}" for q in qs], "censored"]
    if horizon is not None:
        cols.append(f"P(fail ≤ {_num(horizon)})")
    rows = []
    for name, b in blocks:
        row = [name, _num(b.cycles_now), _num(b.rul_cycles.median), _num(b.rul_cycles.mean),
               *[_num(b.rul_cycles.quantiles.get(q)) for q in qs], f"{b.censored_fraction:.3f}"]
        if horizon is not None:
            row.append(_num(b.failure_probability.p, 3))
        rows.append(row)
    o.table(f"remaining useful life of {r.asset_id} (cycles)", cols, rows)
    return EXIT_OK


def _replay(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    state = client.replay_asset(args.asset_id)
    if o.as_json:
        o.json(state)
    else:
        _state_table(o, state)
    return EXIT_OK


def _openapi(args: argparse.Namespace, client: ResonanceClient | None, o: Out) -> int:
    if args.local:
        from app.openapi_export import render
        text = render()
    else:
        if client is None:
            raise RuntimeError("reading the document from a service needs a client")
        text = json.dumps(client.openapi(), indent=2) + "\n"
    if args.output is None:
        o.out.write(text)
    else:
        try:
            args.output.write_text(text, encoding="utf-8")
        except OSError as exc:
            raise UsageError(f"cannot write {args.output}: {exc.strerror}") from None
        print(f"wrote {args.output}", file=o.err)
    return EXIT_OK


def _serve(args: argparse.Namespace) -> int:
    from app import serve

    if not args.no_migrate:
        from app.config import get_settings
        from app.db.migrations import upgrade_to_head
        upgrade_to_head(get_settings().database_url)
    argv = ["--host", args.host, "--port", str(args.port), "--workers", str(args.workers),
            "--log-level", args.log_level]
    return serve.main(argv)


HANDLERS = {
    ("systems", "import"): _system_import, ("systems", "list"): _system_list, ("systems", "show"): _system_show,
    ("systems", "coupling"): _system_coupling, ("systems", "export"): _system_export,
    ("assets", "create"): _asset_create, ("assets", "list"): _asset_list, ("assets", "show"): _asset_show,
    ("assets", "delete"): _asset_delete,
    ("measurements", "push"): _push, ("measurements", "list"): _measurement_list,
    ("fleets", "list"): _fleet_list, ("fleets", "show"): _fleet_show, ("fleets", "fit"): _fleet_fit,
    ("rul", None): _rul, ("replay", None): _replay, ("openapi", None): _openapi,
    ("import-xfmv", None): _system_import, ("export-xfmv", None): _system_export,
}


def main(argv: Sequence[str] | None = None, *, transport: httpx.BaseTransport | None = None,
         stdout: TextIO | None = None, stderr: TextIO | None = None) -> int:
    """Entry point of the ``resonance`` console script; returns the exit status.

    ``transport`` replaces the network (tests pass an ``httpx.MockTransport``).
    """
    out, err = stdout or sys.stdout, stderr or sys.stderr
    args = build_parser().parse_args(argv)
    if args.command == "serve":
        return _serve(args)
    handler = HANDLERS[(args.command, getattr(args, "action", None))]
    o = Out(out, err, bool(getattr(args, "json", False)))
    url = getattr(args, "url", None)
    try:
        if args.command == "openapi" and args.local:
            return _openapi(args, None, o)
        retry = RetryPolicy(retries=max(0, args.retries)) if hasattr(args, "retries") else None
        with ResonanceClient(url, getattr(args, "key", None), transport=transport, retry=retry) as client:
            return handler(args, client, o)
    except UsageError as exc:
        print(f"resonance: {exc}", file=err)
        return EXIT_USAGE
    except ResonanceError as exc:
        print(exc.describe(), file=err)
        return EXIT_REFUSED if exc.status < 500 else EXIT_UNAVAILABLE
    except ResonanceConnectionError as exc:
        print(str(exc), file=err)
        return EXIT_UNAVAILABLE
    except ValidationError as exc:
        print(f"the service at {url or 'the default URL'} answered with an unexpected body: {exc}", file=err)
        return EXIT_UNAVAILABLE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
