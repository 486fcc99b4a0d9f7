"""``resonance loads push|list|delete``: a component's declared load history (SPEC §7; docs/duty.md).

A load record says: from ``cycles`` on, this component runs at this load. ``push`` reads them from
a CSV file and posts them in all-or-nothing batches; the service counts a record it holds already
(the same ``id`` and content, or without an id the same component, cycles and load) as a
duplicate, so running the same command again after an interruption stores nothing twice.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
from collections.abc import Iterator
from dataclasses import dataclass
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
    clock_line,
    columns_help,
    describe_load,
    num,
    paging,
    when,
)
from app.client import ResonanceClient, ResonanceConnectionError, ResonanceError

#: the most records in one batch (LoadRecordsIn's maxItems in openapi/openapi.json)
MAX_BATCH = 5000
KINDS = ("delta_sigma_mpa", "delta_p_n")
#: what each CSV column holds (``loads push --help`` lists them)
CSV_COLUMNS = {
    "component": "the component's id in the asset (required)",
    "cycles": "from this cycle count on, the component runs at the load (required)",
    "kind": "delta_sigma_mpa (a stress range, MPa) or delta_p_n (a force range, N); with value",
    "value": "the load range, in the kind's unit",
    "delta_sigma_mpa": "instead of kind and value: the stress range in MPa",
    "delta_p_n": "instead of kind and value: the force range in N",
    "stress_ratio": "R in [0, 1), kept with the record (optional)",
    "id": "a client id, unique per record (optional; makes a batch safe to retry)",
}
OPTIONAL = ("stress_ratio", "id")

PUSH_FILE_HELP = """\
The file is CSV with a header line naming its columns, in any order:

{columns}

Give either kind and value, or one column per kind (each row fills exactly one). The load
takes the kind the component's geometry takes (delta_sigma_mpa on the infinite plate,
delta_p_n on ct, either on mt). Lines starting with '#' and empty lines are skipped. Example:

  component,cycles,kind,value,id
  rotor,20000,delta_p_n,13200,hist-2026-q3
  rotor,26000,delta_p_n,13200,hist-2026-q4

A record at the load already holding is a usage report: it only advances the component's
clock. One before the component's last reading replays the component. Running the same
command again is safe: what is stored already is counted as duplicates."""


def register(cmd: Commands) -> None:
    loads = cmd.group("loads", "load records: push a file of a component's load history, list or delete one")
    p = cmd.add("push", "post a CSV file of load records to an asset", push, loads,
                epilog=PUSH_FILE_HELP.format(columns=columns_help(CSV_COLUMNS)),
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("asset_id", metavar="ASSET")
    p.add_argument("file", type=Path, metavar="FILE.csv", help="CSV load records (the columns are listed below)")
    p.add_argument("--batch-size", type=int, default=MAX_BATCH, metavar="N",
                   help=f"records per request (1-{MAX_BATCH}, default {MAX_BATCH})")
    ls = cmd.add("list", "list the stored load records, by component and cycles", load_list, loads)
    ls.add_argument("asset_id", metavar="ASSET")
    ls.add_argument("--component")
    paging(ls, limit=100)
    rm = cmd.add("delete", "remove a stored load record: its component replays if it lay before its last reading",
                 delete, loads)
    rm.add_argument("asset_id", metavar="ASSET")
    rm.add_argument("record_id", type=int, metavar="RECORD_ID", help="the record's record_id (loads list shows it)")


# --- reading the file -----------------------------------------------------------------------------

@dataclass
class LoadRow:
    line: int
    data: dict[str, Any]


def _number(raw: dict[str, Any], name: str, line: int) -> None:
    if name not in raw:
        return
    try:
        value = float(raw[name])
    except ValueError:
        raise UsageError(f"line {line}: {name}: {raw[name]!r} is not a number") from None
    if not math.isfinite(value):
        raise UsageError(f"line {line}: {name}: {raw[name]!r} is not a finite number")
    raw[name] = value


def _validated(raw: dict[str, Any], line: int) -> LoadRow:
    from pydantic import ValidationError

    from app.client.models import LoadRecordIn

    try:
        record = LoadRecordIn.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err.get("loc", ())) or "row"
        raise UsageError(f"line {line}: {where}: {err.get('msg')}") from None
    return LoadRow(line, record.model_dump(mode="json", exclude_unset=True, by_alias=True))


def _header(fields: list[str]) -> tuple[bool, list[str]]:
    """Whether the header gives the load as kind and value (else one column per kind), and its kind columns."""
    missing = [h for h in ("component", "cycles") if h not in fields]
    by_kind = [k for k in KINDS if k in fields]
    pair = [h for h in ("kind", "value") if h in fields]
    form = ("either kind,value or a delta_sigma_mpa or delta_p_n column, and optionally "
            f"{', '.join(OPTIONAL)}")
    if missing:
        raise UsageError(f"the CSV header must name component, cycles and {form}; missing: {', '.join(missing)}")
    if pair and by_kind:
        raise UsageError(f"the CSV header names both kind,value and {', '.join(by_kind)}: give the load one way")
    if len(pair) == 1:
        raise UsageError(f"the CSV header names {pair[0]} without {'value' if pair[0] == 'kind' else 'kind'}")
    if not pair and not by_kind:
        raise UsageError(f"the CSV header must name component, cycles and {form}; no load column")
    unknown = [h for h in fields if h not in CSV_COLUMNS]
    if unknown:
        raise UsageError(f"unknown CSV column(s) {', '.join(unknown)}; the columns are {', '.join(CSV_COLUMNS)}")
    return bool(pair), by_kind


def _csv_rows(text: str) -> Iterator[LoadRow]:
    reader = csv.DictReader(io.StringIO(text), skipinitialspace=True)
    fields = [h.strip() for h in (reader.fieldnames or [])]
    kind_value, by_kind = _header(fields)
    reader.fieldnames = fields
    for record in reader:
        line = reader.line_num
        if None in record:
            raise UsageError(f"line {line}: more fields than the header names")
        values = {k: (v.strip() if isinstance(v, str) else v) for k, v in record.items()}
        if not any(values.values()) or str(values.get("component") or "").startswith("#"):
            continue
        raw: dict[str, Any] = {k: v for k, v in values.items() if v not in ("", None)}
        if kind_value:
            kind = raw.pop("kind", None)
            if kind not in KINDS:
                got = "missing" if kind is None else f"{kind!r} is not {' or '.join(KINDS)}"
                raise UsageError(f"line {line}: kind: {got}")
            if "value" not in raw:
                raise UsageError(f"line {line}: value: missing")
            _number(raw, "value", line)
            raw["load"] = {kind: raw.pop("value")}
        else:
            given = [k for k in by_kind if k in raw]
            if len(given) != 1:
                raise UsageError(f"line {line}: give exactly one of {' and '.join(by_kind)}"
                                 if len(by_kind) > 1 else f"line {line}: {by_kind[0]}: missing")
            _number(raw, given[0], line)
            raw["load"] = {given[0]: raw.pop(given[0])}
        for name in ("cycles", "stress_ratio"):
            _number(raw, name, line)
        yield _validated(raw, line)


def read_loads(path: Path) -> list[LoadRow]:
    """The file's load records, validated, in file order; two rows that contradict each other (another
    load at the same component and cycles, or one id with two contents) are a usage error here."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise UsageError(f"{path} is not UTF-8 text") from None
    try:
        rows = list(_csv_rows(text))
    except UsageError as exc:
        raise UsageError(f"{path}: {exc}") from None
    if not rows:
        raise UsageError(f"{path} holds no load records")
    at: dict[tuple[str, float], LoadRow] = {}
    ids: dict[str, LoadRow] = {}
    for row in rows:
        content = {k: v for k, v in row.data.items() if k != "id"}
        key = (row.data["component"], row.data["cycles"])
        held = at.setdefault(key, row)
        if {k: v for k, v in held.data.items() if k != "id"} != content:
            raise UsageError(f"{path}: line {row.line}: {key[0]!r} has another record at cycles {key[1]:g} "
                             f"on line {held.line}")
        if "id" in row.data:
            first = ids.setdefault(row.data["id"], row)
            if first.data != row.data:
                raise UsageError(f"{path}: line {row.line}: id {row.data['id']!r} names another record on "
                                 f"line {first.line}")
    return rows


# --- the commands -----------------------------------------------------------------------------------

def _item_index(exc: ResonanceError) -> int | None:
    """The batch index of the record a refused batch names (``errors[].loc`` ``["body", "loads", i, …]``)."""
    for err in exc.errors:
        loc = err.get("loc", [])
        if len(loc) >= 3 and loc[:2] == ["body", "loads"] and isinstance(loc[2], int):
            return loc[2]
    return None


def push(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    if not 1 <= args.batch_size <= MAX_BATCH:
        raise UsageError(f"--batch-size must be between 1 and {MAX_BATCH}")
    rows = read_loads(args.file)
    applied = duplicates = sent = 0
    replayed: list[str] = []
    state = None
    batches = [rows[i:i + args.batch_size] for i in range(0, len(rows), args.batch_size)]
    try:
        for batch in batches:
            try:
                answer = client.post_loads(args.asset_id, [r.data for r in batch])
            except ResonanceError as exc:
                index = _item_index(exc)
                if index is not None and 0 <= index < len(batch):
                    where = f" (line {batch[index].line} of {args.file})"
                else:
                    where = f" (in the batch of lines {batch[0].line}-{batch[-1].line} of {args.file})"
                print(exc.describe() + where, file=o.err)
                before = f"; the {sent} of {len(rows)} records before it were" if sent else ""
                print(f"nothing of that batch was stored{before}. Fix the file and run the same command again: "
                      "what is stored is counted as duplicates", file=o.err)
                return EXIT_REFUSED if exc.status < 500 else EXIT_UNAVAILABLE
            sent += len(batch)
            applied += answer.applied
            duplicates += answer.duplicates
            replayed += [cid for cid in answer.replayed if cid not in replayed]
            state = answer.state
    except ResonanceConnectionError as exc:
        print(f"{exc}\n{sent} of {len(rows)} records were stored; run the same command again to go on "
              "(what is stored is counted as duplicates)", file=o.err)
        return EXIT_UNAVAILABLE
    except KeyboardInterrupt:
        print(f"interrupted after {sent} of {len(rows)} records; run the same command again to go on", file=o.err)
        return EXIT_INTERRUPTED
    if o.as_json:
        o.json({"asset_id": args.asset_id, "rows": len(rows), "batches": len(batches), "applied": applied,
                "duplicates": duplicates, "replayed": replayed,
                "as_of_cycles": {c.id: c.as_of_cycles for c in state.components} if state is not None else {}})
        return EXIT_OK
    o.line(f"{applied} applied, {duplicates} duplicates; replayed: {', '.join(replayed) or 'none'}")
    if state is not None:
        o.line(clock_line(state))
    return EXIT_OK


def load_list(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    page = client.list_loads(args.asset_id, args.component, args.limit, args.offset)
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"load records ({len(page.items)} of {page.total})",
            ["record", "component", "cycles", "load", "stress ratio", "id", "received"],
            [(r.record_id, r.component, num(r.cycles), describe_load(r.load),
              "" if r.stress_ratio is None else f"{r.stress_ratio:g}", r.id or "", when(r.received_at))
             for r in page.items])
    return EXIT_OK


def delete(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    answer = client.delete_load(args.asset_id, args.record_id)
    if o.as_json:
        o.json(answer)
        return EXIT_OK
    replayed = f"replayed: {', '.join(answer.replayed)}" if answer.replayed else "no component replayed"
    o.line(f"deleted load record {args.record_id} of asset {args.asset_id}; {replayed}")
    o.line(clock_line(answer.state))
    return EXIT_OK
