"""Loading a file of readings into an asset, resumably (``resonance measurements push``).

A file is CSV with a header ``component,cycles,value`` and optionally ``sigma_m``, ``id``
and ``timestamp``, or NDJSON (``.ndjson``/``.jsonl``, or a first character ``{``) with one
``MeasurementIn`` object per line. Pushing it is safe to repeat and to resume after an
interruption; two things make it so (docs/client.md, "How resume works"):

1. **Every row gets a client id.** A row without one is given
   ``row-`` + the first 32 hex digits of SHA-256 over ``component``, ``cycles`` and ``value``
   (as the service compares them: the numbers as floats), so the same reading always gets
   the same id, whichever file or line it comes from. The service recognises a repeated id,
   so every batch may be retried after a lost connection or a 503 without applying
   anything twice.
2. **What is stored is not sent again.** Before sending, the asset's stored measurements
   (retracted ones included) are read, and a row is skipped when its component already
   holds the same value at the same cycles; a row whose reading was retracted is skipped
   too (it was withdrawn on purpose). A row that disagrees with what is stored (another
   value at those cycles, or cycles at or before the component's last stored ones that are
   not stored) is reported with its line and nothing is sent.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from app.client.errors import ResonanceError
from app.client.models import MeasurementIn
from app.client.sync import ResonanceClient

CSV_REQUIRED = ("component", "cycles", "value")
CSV_OPTIONAL = ("sigma_m", "id", "timestamp")
#: what each CSV column holds (``measurements push --help`` lists them)
CSV_COLUMNS = {
    "component": "the component's id in the asset (required)",
    "cycles": "load cycles at the reading, increasing down the file per component (required)",
    "value": "the crack length in metres (required)",
    "sigma_m": "the reading's own noise sd in metres (optional; else the component's)",
    "id": "a client id, unique per reading (optional; one is derived from component, cycles and value)",
    "timestamp": "when it was measured, ISO 8601 (optional)",
}
#: the most measurements in one batch (MeasurementBatch's maxItems in openapi/openapi.json)
MAX_BATCH = 5000


class FileError(ValueError):
    """The file cannot be read as readings (a usage error: nothing was sent)."""


@dataclass
class Row:
    line: int
    data: dict[str, Any]

    @property
    def key(self) -> tuple[str, float]:
        return self.data["component"], self.data["cycles"]


def row_id(component: str, cycles: float, value: float) -> str:
    """The client id of a row that has none: the same reading always gets the same id."""
    text = f"{component}\n{float(cycles)!r}\n{float(value)!r}"
    return "row-" + hashlib.sha256(text.encode()).hexdigest()[:32]


def _validated(raw: dict[str, Any], line: int) -> Row:
    try:
        m = MeasurementIn.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err.get("loc", ())) or "row"
        raise FileError(f"line {line}: {where}: {err.get('msg')}") from None
    for name in ("cycles", "value", "sigma_m"):
        number = getattr(m, name)
        if number is not None and not math.isfinite(number):
            raise FileError(f"line {line}: {name}: {number!r} is not a finite number")
    data = m.model_dump(mode="json", exclude_unset=True, by_alias=True)
    if not data.get("force"):
        data.pop("force", None)
    data.setdefault("id", row_id(m.component, m.cycles, m.value))
    return Row(line, data)


def _csv_rows(text: str) -> Iterator[Row]:
    reader = csv.DictReader(io.StringIO(text), skipinitialspace=True)
    header = [h.strip() for h in (reader.fieldnames or [])]
    missing = [h for h in CSV_REQUIRED if h not in header]
    if missing:
        raise FileError(f"the CSV header must name {', '.join(CSV_REQUIRED)} (and optionally "
                        f"{', '.join(CSV_OPTIONAL)}); missing: {', '.join(missing)}")
    unknown = [h for h in header if h not in CSV_REQUIRED + CSV_OPTIONAL]
    if unknown:
        raise FileError(f"unknown CSV column(s) {', '.join(unknown)}; the columns are "
                        f"{', '.join(CSV_REQUIRED + CSV_OPTIONAL)}")
    reader.fieldnames = header
    for record in reader:
        line = reader.line_num
        if None in record:
            raise FileError(f"line {line}: more fields than the header names")
        values = {k: (v.strip() if isinstance(v, str) else v) for k, v in record.items()}
        if not any(values.values()) or str(values.get("component") or "").startswith("#"):
            continue
        raw: dict[str, Any] = {k: v for k, v in values.items() if v not in ("", None)}
        for number in ("cycles", "value", "sigma_m"):
            if number in raw:
                try:
                    raw[number] = float(raw[number])
                except ValueError:
                    raise FileError(f"line {line}: {number}: {raw[number]!r} is not a number") from None
        yield _validated(raw, line)


def _ndjson_rows(text: str) -> Iterator[Row]:
    for number, raw in enumerate(text.splitlines(), start=1):
        if not raw.strip():
            continue
        try:
            data = json.loads(raw)
        except ValueError as exc:
            raise FileError(f"line {number}: not JSON: {exc}") from None
        if not isinstance(data, dict):
            raise FileError(f"line {number}: expected a JSON object")
        yield _validated(data, number)


def read_rows(path: Path) -> list[Row]:
    """The file's readings, validated, each with an id; in file order."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise FileError(f"cannot read {path}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise FileError(f"{path} is not UTF-8 text") from None
    ndjson = path.suffix.lower() in (".ndjson", ".jsonl") or text.lstrip().startswith("{")
    rows = list(_ndjson_rows(text) if ndjson else _csv_rows(text))
    if not rows:
        raise FileError(f"{path} holds no readings")
    # each component's cycles must increase; an identical repeated reading is dropped here
    last: dict[str, Row] = {}
    unique: list[Row] = []
    for row in rows:
        comp, cycles = row.key
        prev = last.get(comp)
        if prev is not None and cycles <= prev.data["cycles"]:
            if cycles == prev.data["cycles"] and row.data["value"] == prev.data["value"]:
                continue
            raise FileError(f"line {row.line}: cycles {cycles:g} of {comp!r} are not after line "
                            f"{prev.line}'s {prev.data['cycles']:g} (cycles must increase per component)")
        last[comp] = row
        unique.append(row)
    return unique


@dataclass
class Plan:
    """What a push will send, and what it skips because it is stored already."""

    to_send: list[Row]
    stored: int = 0
    retracted: int = 0
    conflicts: list[str] = field(default_factory=list)


def plan(client: ResonanceClient, asset_id: str, rows: list[Row]) -> Plan:
    """Compare the rows with the asset's stored measurements (see the module's docstring)."""
    components = {c.id for c in client.read_asset(asset_id).components}
    stored: dict[tuple[str, float], list[tuple[float, bool]]] = {}
    last: dict[str, float] = {}
    for m in client.iter_measurements(asset_id, include_retracted=True):
        stored.setdefault((m.component, m.cycles), []).append((m.value, m.retracted_at is not None))
        if m.retracted_at is None:
            last[m.component] = max(last.get(m.component, m.cycles), m.cycles)
    out = Plan(to_send=[])
    for row in rows:
        comp, cycles = row.key
        value = row.data["value"]
        if comp not in components:
            out.conflicts.append(f"line {row.line}: the asset has no component {comp!r} "
                                 f"(it has {', '.join(sorted(components))})")
            continue
        here = stored.get(row.key, [])
        if any(v == value and not retracted for v, retracted in here):
            out.stored += 1
        elif any(v == value and retracted for v, retracted in here):
            out.retracted += 1
        elif any(not retracted for _, retracted in here):
            held = next(v for v, retracted in here if not retracted)
            out.conflicts.append(f"line {row.line}: {comp!r} holds {held!r} at cycles {cycles:g}, "
                                 f"the file says {value!r}")
        elif comp in last and cycles <= last[comp]:
            out.conflicts.append(f"line {row.line}: cycles {cycles:g} of {comp!r} are not after the "
                                 f"last stored {last[comp]:g}, and no reading is stored there")
        else:
            out.to_send.append(row)
    return out


@dataclass
class PushResult:
    applied: int = 0
    duplicates: int = 0
    refused: list[tuple[int, str]] = field(default_factory=list)
    rul_median: float | None = None


def rul_median(client: ResonanceClient, asset_id: str) -> float | None:
    try:
        return client.read_asset_rul(asset_id, quantiles="0.5").system.rul_cycles.median
    except ResonanceError:
        return None


def batches(rows: list[Row], size: int) -> Iterable[list[Row]]:
    size = max(1, min(size, MAX_BATCH))
    for start in range(0, len(rows), size):
        yield rows[start:start + size]


def item_index(exc: ResonanceError) -> int | None:
    """The batch index of the measurement a refused batch names (``reading.item``, or the
    ``errors[].loc`` ``["body", "measurements", i, ...]``), if it names one."""
    reading = exc.reading
    if reading is not None and isinstance(reading.get("item"), int):
        return reading["item"]
    for err in exc.errors:
        loc = err.get("loc", [])
        if len(loc) >= 3 and loc[:2] == ["body", "measurements"] and isinstance(loc[2], int):
            return loc[2]
    return None


def is_refused_reading(exc: ResonanceError) -> bool:
    """Whether a 422 is the bad-reading guard's (an impossible value or an outlier)."""
    return exc.status == 422 and exc.reading is not None


class Refused(Exception):
    """A batch was refused: the problem and the file line of the row at fault (when known)."""

    def __init__(self, error: ResonanceError, line: int | None) -> None:
        super().__init__(str(error))
        self.error, self.line = error, line


def push(client: ResonanceClient, asset_id: str, rows: list[Row], *, batch_size: int = 500,
         skip_refused: bool = False, on_batch: Callable[[int, PushResult], None] | None = None,
         rul_every_s: float = 1.0) -> PushResult:
    """Send ``rows`` in batches; ``on_batch(n_rows_done, result)`` after each one.

    A refused reading (the bad-reading guard's 422) stops the push with :class:`Refused`,
    or with ``skip_refused`` is left out (and listed in the result) while its batch is sent
    again without it. The RUL median is read at most every ``rul_every_s`` and at the end.
    """
    result = PushResult()
    last_rul = 0.0
    for batch in batches(rows, batch_size):
        pending = list(batch)
        while pending:
            try:
                answer = client.post_measurements(asset_id, [r.data for r in pending])
            except ResonanceError as exc:
                index = item_index(exc)
                row = pending[index] if index is not None and 0 <= index < len(pending) else None
                if skip_refused and row is not None and is_refused_reading(exc):
                    result.refused.append((row.line, exc.detail))
                    pending.remove(row)
                    continue
                raise Refused(exc, row.line if row is not None else None) from exc
            result.applied += answer.applied
            result.duplicates += answer.duplicates
            pending = []
        now = time.monotonic()
        if now - last_rul >= rul_every_s:
            result.rul_median = rul_median(client, asset_id)
            last_rul = now
        if on_batch is not None:
            on_batch(len(batch), result)
    result.rul_median = rul_median(client, asset_id)
    return result
