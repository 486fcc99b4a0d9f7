"""``resonance renew``, ``renewals list|delete`` and ``life-records``: a component's lives (SPEC §8.2).

A renewal (a repair or a replacement) ends a component's life at a cycle count and starts the
next from a fresh crack. The command line takes the crack in millimetres, as an inspection
reports it, and sends it in metres, as the API takes every length.
"""

from __future__ import annotations

import argparse
import math
from decimal import Decimal, InvalidOperation
from typing import Any

from app.cli.common import EXIT_OK, Commands, Out, UsageError, num, when
from app.client import ResonanceClient


def millimetres(text: str) -> Decimal:
    """A length in mm as typed (kept exact, so 0.1 mm is sent as 0.0001 m, not 1.0000000000000002e-04)."""
    try:
        value = Decimal(text.strip())
    except InvalidOperation:
        raise argparse.ArgumentTypeError(f"not a number of millimetres: {text!r}") from None
    if not value.is_finite():
        raise argparse.ArgumentTypeError(f"not a finite number of millimetres: {text!r}")
    return value


def to_metres(mm: Decimal) -> float:
    return float(mm.scaleb(-3))


def register(cmd: Commands) -> None:
    r = cmd.add("renew", "renew a component after a repair or a replacement: its next life starts from a "
                         "fresh crack", renew,
                description="Renew a component after a repair or a replacement (POST .../renewals): its "
                            "current life ends at --cycles and the next starts from a fresh crack. After a "
                            "repair the Paris constants keep their posterior; after a replacement they are "
                            "drawn from the component's prior. Readings before --cycles stay in the old life.")
    r.add_argument("asset_id", metavar="ASSET")
    r.add_argument("component", metavar="COMPONENT")
    r.add_argument("--kind", required=True, choices=("repair", "replace"), help="repair or replace")
    r.add_argument("--cycles", required=True, type=float, metavar="N",
                   help="where the renewal acts: after the component's last reading")
    r.add_argument("--crack-mm", required=True, type=millimetres, metavar="MM",
                   help="the crack after the renewal, in millimetres (sent in metres)")
    r.add_argument("--crack-sd-mm", type=millimetres, metavar="MM",
                   help="its uncertainty (sd) in millimetres (default: the service's, 0: fixed at --crack-mm)")
    r.add_argument("--note", metavar="TEXT", help="what was done (stored with the renewal)")

    renewals = cmd.group("renewals", "a component's renewals: list them, delete the last one")
    lst = cmd.add("list", "list a component's renewals, oldest first", renewal_list, renewals)
    lst.add_argument("asset_id", metavar="ASSET")
    lst.add_argument("component", metavar="COMPONENT")
    de = cmd.add("delete", "delete a component's last renewal, whose life has no reading: it is replayed "
                           "without it", renewal_delete, renewals)
    de.add_argument("asset_id", metavar="ASSET")
    de.add_argument("component", metavar="COMPONENT")
    de.add_argument("record_id", type=int, metavar="RECORD_ID", help="the renewal's record (renewals list shows it)")

    lr = cmd.add("life-records", "a component's life records: renewals and reconfigurations, oldest first",
                 life_records)
    lr.add_argument("asset_id", metavar="ASSET")
    lr.add_argument("component", metavar="COMPONENT")


def _mm(value: float | None) -> str:
    return "–" if value is None else num(value * 1000.0)


def describe_crack(crack: Any) -> str:
    """``crack 1 mm (sd 0.1 mm)`` from a ``crack_m`` in metres."""
    if crack is None:
        return "crack –"
    sd = crack.sd or 0.0
    return f"crack {_mm(crack.mean)} mm" + (f" (sd {_mm(sd)} mm)" if sd else " (fixed)")


def life_line(state: Any) -> str:
    """The component's current life and where it stands: ``c1 is in life 2 from 1,050 cycles: …``."""
    start = state.life_start_cycles if state.life_start_cycles is not None else 0.0
    return (f"{state.id} is in life {state.life} from {num(start)} cycles: crack {_mm(state.crack_m.mean)} mm "
            f"(sd {_mm(state.crack_m.sd)} mm) at {num(state.cycles)} cycles, log10 C {num(state.log10_c.mean)}, "
            f"m {num(state.m.mean)}, {state.n_particles} particles")


def renewal_text(record: Any) -> str:
    text = (f"renewal {record.record_id} of {record.component} at {num(record.cycles)} cycles "
            f"({record.renewal}): {describe_crack(record.crack_m)}")
    return text + (f"; note: {record.note}" if record.note else "")


def renew(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    if args.crack_mm <= 0:
        raise UsageError(f"--crack-mm must be more than 0, got {args.crack_mm}")
    crack: dict[str, float] = {"mean": to_metres(args.crack_mm)}
    if args.crack_sd_mm is not None:
        if args.crack_sd_mm < 0:
            raise UsageError(f"--crack-sd-mm must be 0 or more, got {args.crack_sd_mm}")
        crack["sd"] = to_metres(args.crack_sd_mm)
    if not math.isfinite(args.cycles):
        raise UsageError(f"--cycles must be a finite number, got {args.cycles}")
    stored = client.renew(args.asset_id, args.component, args.cycles, args.kind, crack, note=args.note)
    if o.as_json:
        o.json(stored)
        return EXIT_OK
    record = stored.record
    if stored.duplicate:
        o.line(f"already stored, nothing changed: {renewal_text(record)}")
    else:
        o.line(f"stored {renewal_text(record)}")
    o.line(life_line(stored.state))
    return EXIT_OK


def renewal_list(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    page = client.list_renewals(args.asset_id, args.component)
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"renewals of {args.component} of {args.asset_id} ({page.total}, oldest first)",
            ["record", "cycles", "life", "kind", "crack (mm)", "sd (mm)", "after reading", "note", "created"],
            [(r.record_id, num(r.cycles), r.life, r.renewal, _mm(r.crack_m.mean if r.crack_m else None),
              _mm((r.crack_m.sd or 0.0) if r.crack_m else None), num(r.after_cycles), r.note or "",
              when(r.created_at)) for r in page.items])
    return EXIT_OK


def renewal_delete(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    deleted = client.delete_renewal(args.asset_id, args.component, args.record_id)
    if o.as_json:
        o.json(deleted)
        return EXIT_OK
    o.line(f"deleted {renewal_text(deleted.record)}")
    o.line(life_line(deleted.state))
    return EXIT_OK


def _change(change: Any, digits: int = 4) -> str:
    if change is None:
        return ""
    return f"{num(change.before, digits)} -> {num(change.after, digits)}"


def describe_record(r: Any) -> str:
    """What a life record did: the renewal's kind and crack, or what reconfigured the component and how."""
    if r.kind == "renewal":
        return f"{r.renewal}, {describe_crack(r.crack_m)}" + (f"; {r.note}" if r.note else "")
    if r.cause == "revision":
        cause = f"revision {r.revision} of system {r.system_id}" if r.revision is not None else "system revision"
    else:
        cause = f"rebound to unit {r.unit_id}" if r.unit_id else "unbound from its unit"
    parts = [cause]
    if r.n_particles is not None:
        parts.append(f"particles {_change(r.n_particles)}")
    if r.disturbance_scale is not None:
        parts.append(f"disturbance scale {_change(r.disturbance_scale)}")
    return ", ".join(parts)


def life_records(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    page = client.list_life_records(args.asset_id, args.component)
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"life records of {args.component} of {args.asset_id} ({page.total}, oldest first)",
            ["record", "kind", "cycles", "life", "after reading", "what", "created"],
            [(r.record_id, r.kind, num(r.cycles), r.life, num(r.after_cycles), describe_record(r), when(r.created_at))
             for r in page.items])
    return EXIT_OK
