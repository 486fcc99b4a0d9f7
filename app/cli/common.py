"""What every command of ``resonance`` shares: exit codes, the common options, output, file reading."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

from app.client import DEFAULT_URL, KEY_ENV, URL_ENV, ResonanceClient

EXIT_OK, EXIT_USAGE, EXIT_REFUSED, EXIT_UNAVAILABLE = 0, 2, 3, 4
#: a closed standard output (``resonance … | head``): the status a shell gives a program ended by SIGPIPE
EXIT_BROKEN_PIPE = 141
EXIT_INTERRUPTED = 130


class UsageError(Exception):
    """A local problem with the command (exit 2): nothing was sent."""


class Out:
    """Where a command writes: rich consoles on stdout and stderr, and whether to print JSON."""

    def __init__(self, out: TextIO, err: TextIO, as_json: bool) -> None:
        from rich.console import Console

        self.out, self.err, self.as_json = out, err, as_json
        tty = getattr(out, "isatty", lambda: False)()
        # a pipe or a file gets whole tables, not ones cut to 80 columns
        self.console = Console(file=out, highlight=False, soft_wrap=False, width=None if tty else 200)

    def json(self, data: Any) -> None:
        print(json.dumps(plain(data), indent=2), file=self.out)

    def json_line(self, data: Any) -> None:
        """One compact JSON document on one line (NDJSON), flushed at once (for a follower)."""
        print(json.dumps(plain(data), separators=(",", ":")), file=self.out, flush=True)

    def line(self, text: str, flush: bool = False) -> None:
        print(text, file=self.out, flush=flush)

    def note(self, text: str) -> None:
        """A line on standard error: progress and hints, never data."""
        print(text, file=self.err, flush=True)

    def table(self, title: str | None, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
        from rich.table import Table

        table = Table(title=title, title_justify="left")
        for i, col in enumerate(columns):
            table.add_column(col, justify="left" if i == 0 else "right")
        for row in rows:
            table.add_row(*["" if v is None else str(v) for v in row])
        self.console.print(table)


def plain(data: Any) -> Any:
    """A model (or a list of them) as the API's JSON."""
    if hasattr(data, "model_dump"):
        return data.model_dump(mode="json", by_alias=True)
    if isinstance(data, list):
        return [plain(item) for item in data]
    return data


#: a command: its parsed arguments, a client on the service, where to write; returns the exit status
Handler = Callable[[argparse.Namespace, ResonanceClient, Out], int]


def common_options() -> argparse.ArgumentParser:
    """``--url``, ``--key``, ``--json`` and ``--retries``, accepted before or after any command."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--url", default=argparse.SUPPRESS,
                        help=f"service base URL (default ${URL_ENV} or {DEFAULT_URL}); http:// is assumed "
                             "when it names no scheme, as in localhost:8000")
    common.add_argument("--key", default=argparse.SUPPRESS,
                        help=f"API key, sent as a Bearer token (default ${KEY_ENV})")
    common.add_argument("--json", action="store_true", default=argparse.SUPPRESS,
                        help="print the API's JSON instead of a table")
    common.add_argument("--retries", type=int, default=argparse.SUPPRESS, metavar="N",
                        help="retries of a safe request after a connection error or a 503 (default 5); "
                             "given, a service not reachable yet is waited for too")
    return common


class Commands:
    """Adds the parsers of one resource, each taking the common options and naming its handler."""

    def __init__(self, sub: Any, common: argparse.ArgumentParser) -> None:
        self.sub, self.common = sub, common

    def add(self, name: str, help_: str, handler: Handler, group: Any = None, **kw: Any) -> argparse.ArgumentParser:
        parser: argparse.ArgumentParser = (group or self.sub).add_parser(
            name, help=help_, description=kw.pop("description", help_), parents=[self.common], **kw)
        parser.set_defaults(handler=handler)
        return parser

    def group(self, name: str, help_: str) -> Any:
        """A command with actions (``resonance NAME ACTION …``)."""
        return self.sub.add_parser(name, help=help_, description=help_).add_subparsers(
            dest="action", required=True, metavar="ACTION")


def paging(p: argparse.ArgumentParser, limit: int = 50) -> argparse.ArgumentParser:
    p.add_argument("--limit", type=int, default=limit)
    p.add_argument("--offset", type=int, default=0)
    return p


def life_option(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """``--life N``: only the rows of the component's life N (1 until its first renewal; SPEC §8.2)."""
    p.add_argument("--life", type=int, metavar="N", help="only rows of this life (1 until the first renewal)")
    return p


def checked_life(args: argparse.Namespace) -> int | None:
    life: int | None = getattr(args, "life", None)
    if life is not None and life < 1:
        raise UsageError(f"--life must be 1 or more, got {life}")
    return life


def num(value: float | None, digits: int = 4) -> str:
    if value is None:
        return "–"
    if abs(value) >= 1000:
        return f"{value:,.0f}"
    return f"{value:.{digits}g}"


def when(value: Any) -> str:
    """A datetime to the second (``""`` for none)."""
    return value.isoformat(timespec="seconds") if value is not None else ""


def load_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UsageError(f"{path} is not valid JSON: {exc}") from None


def load_object(path: Path, what: str) -> dict[str, Any]:
    data = load_json(path)
    if not isinstance(data, dict):
        raise UsageError(f"{path} must hold a JSON object ({what})")
    return data


def read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror}") from None


def write_output(o: Out, data: bytes | str, output: Path | None) -> None:
    """``data`` to the file ``output``, or to standard output."""
    if output is None:
        if isinstance(data, str):
            o.out.write(data)
        elif o.out is sys.stdout:
            sys.stdout.flush()
            sys.stdout.buffer.write(data)
        else:
            o.out.write(data.decode("utf-8"))
        return
    try:
        if isinstance(data, str):
            output.write_text(data, encoding="utf-8")
        else:
            output.write_bytes(data)
    except OSError as exc:
        raise UsageError(f"cannot write {output}: {exc.strerror}") from None


#: the most blocks of a duty a table's footnote spells out (``--json`` shows them all)
DUTY_BLOCKS_SHOWN = 4


def describe_load(load: Any) -> str:
    """A load as the API writes it (``{"delta_p_n": 13200.0}``), for a person: ``ΔP 13,200 N``."""
    data = load.model_dump(exclude_none=True) if hasattr(load, "model_dump") else dict(load or {})
    parts = []
    for kind, value in data.items():
        if kind == "delta_sigma_mpa":
            parts.append(f"Δσ {num(value)} MPa")
        elif kind == "delta_p_n":
            parts.append(f"ΔP {num(value)} N")
        else:
            parts.append(f"{kind} {value}")
    return ", ".join(parts) or "–"


def describe_duty(blocks: Sequence[Any]) -> str:
    """A duty (the ``assumed_duty`` of a RUL answer): ``10,000 cycles at ΔP 13,200 N, then until
    failure at 80 % ΔP 12,000 N + 20 % ΔP 15,000 N``; after a few blocks, how many there are."""
    parts = []
    for b in blocks[:DUTY_BLOCKS_SHOWN]:
        if b.spectrum:
            what = " + ".join(f"{e.share * 100:.4g} % {describe_load(e.load)}" for e in b.spectrum)
        else:
            what = describe_load(b.load)
        span = "until failure" if b.cycles is None else f"{num(b.cycles)} cycles"
        parts.append(f"{span} at {what}")
    text = ", then ".join(parts)
    if len(blocks) > DUTY_BLOCKS_SHOWN:
        text += f", then … ({len(blocks)} blocks in all; --json shows them)"
    return text


def clock_line(state: Any) -> str:
    """Each component's clock (``as_of_cycles``) from an asset state: ``clock: c1 1,000, c2 800 cycles``."""
    clocks = [f"{c.id} {num(c.as_of_cycles if c.as_of_cycles is not None else c.cycles)}" for c in state.components]
    return f"clock (as_of_cycles): {', '.join(clocks)} cycles"


def columns_help(columns: dict[str, str]) -> str:
    """A push command's file columns, one per line with its meaning, for its help's epilog."""
    width = max(len(name) for name in columns)
    return "\n".join(f"  {name.ljust(width)}  {text}" for name, text in columns.items())
