"""``resonance measurements push|list|retract|correct``: readings in, and the ones that should not be."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.cli.common import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_REFUSED,
    EXIT_UNAVAILABLE,
    Commands,
    Out,
    UsageError,
    checked_life,
    columns_help,
    life_option,
    num,
    paging,
    when,
)
from app.client import ResonanceClient, ResonanceConnectionError
from app.client.push import CSV_COLUMNS, MAX_BATCH

PUSH_FILE_HELP = """\
The file is CSV with a header line naming its columns, in any order:

{columns}

or NDJSON (.ndjson or .jsonl, or a first character '{{'): one measurement object per line
with the same fields (as in POST /v1/assets/{{id}}/measurements). Lines starting with '#'
and empty lines are skipped. Example:

  component,cycles,value
  rotor,1000,0.01012
  rotor,2000,0.01031

Running the same command again after an interruption sends only what is not stored yet
(docs/client.md, "How resume works")."""


def register(cmd: Commands) -> None:
    meas = cmd.group("measurements", "measurements: push a file of readings, list, retract or correct one")
    p = cmd.add("push", "load a CSV or NDJSON file of readings into an asset (resumable)", push, meas,
                epilog=PUSH_FILE_HELP.format(columns=columns_help(CSV_COLUMNS)),
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("asset_id", metavar="ASSET")
    p.add_argument("file", type=Path, metavar="FILE", help="CSV or NDJSON readings (the columns are listed below)")
    p.add_argument("--batch-size", type=int, default=500, help=f"readings per request (1-{MAX_BATCH}, default 500)")
    p.add_argument("--skip-refused", action="store_true",
                   help="leave out readings the service refuses as impossible or outliers, and go on")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    ml = cmd.add("list", "list the stored measurements", measurement_list, meas)
    ml.add_argument("asset_id", metavar="ASSET")
    ml.add_argument("--component")
    ml.add_argument("--include-retracted", action="store_true")
    life_option(ml)
    paging(ml, limit=100)
    rt = cmd.add("retract", "withdraw a stored measurement: the component's session is rebuilt without it",
                 retract, meas)
    rt.add_argument("asset_id", metavar="ASSET")
    rt.add_argument("seq", type=int, metavar="SEQ", help="the measurement's seq (measurements list shows it)")
    co = cmd.add("correct", "change a stored measurement's value or sigma_m: the session is rebuilt with it",
                 correct, meas)
    co.add_argument("asset_id", metavar="ASSET")
    co.add_argument("seq", type=int, metavar="SEQ", help="the measurement's seq (measurements list shows it)")
    co.add_argument("--value", type=float, metavar="METRES", help="the corrected crack length")
    co.add_argument("--sigma-m", type=float, metavar="METRES", help="the corrected noise sd of the reading")
    co.add_argument("--force", action="store_true",
                    help="apply the corrected value even if the outlier guard would refuse it")


def measurement_list(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    page = client.list_measurements(args.asset_id, args.component, args.include_retracted, args.limit, args.offset,
                                    life=checked_life(args))
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"measurements ({len(page.items)} of {page.total})" + (f", life {args.life}" if args.life else ""),
            ["seq", "component", "life", "cycles", "value (m)", "sigma_m", "id", "treatment", "retracted"],
            [(m.seq, m.component, m.life, num(m.cycles), repr(m.value), m.sigma_m or "", m.id or "", m.treatment,
              when(m.retracted_at)) for m in page.items])
    return EXIT_OK


def _changed(o: Out, changed: Any, verb: str) -> None:
    m, change, state = changed.measurement, changed.change, changed.state
    text = f"{verb} measurement {m.seq} of {m.component} at cycles {num(m.cycles)}"
    if change.after is not None:
        before, after = change.before, change.after
        text += f": value {before.value!r} → {after.value!r}"
        if before.sigma_m != after.sigma_m:
            text += f", sigma_m {before.sigma_m!r} → {after.sigma_m!r}"
    o.line(text)
    o.line(f"{state.id} rebuilt: cycles {num(state.cycles)}, crack {num(state.crack_m.mean, 5)} m "
           f"(sd {num(state.crack_m.sd, 3)})")


def retract(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    changed = client.retract_measurement(args.asset_id, args.seq)
    if o.as_json:
        o.json(changed)
    else:
        _changed(o, changed, "retracted")
    return EXIT_OK


def correct(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    if args.value is None and args.sigma_m is None:
        raise UsageError("give --value, --sigma-m or both")
    changed = client.correct_measurement(args.asset_id, args.seq, args.value, args.sigma_m, args.force)
    if o.as_json:
        o.json(changed)
    else:
        _changed(o, changed, "corrected")
    return EXIT_OK


def push(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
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

    if not 1 <= args.batch_size <= pushing.MAX_BATCH:
        raise UsageError(f"--batch-size must be between 1 and {pushing.MAX_BATCH}")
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
        return EXIT_INTERRUPTED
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
