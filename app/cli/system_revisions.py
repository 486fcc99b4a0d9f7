"""``resonance systems revise|revisions``: a new revision of a system and the list of them (SPEC §8.1)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.cli.common import EXIT_OK, Commands, Out, UsageError, load_json, load_object, num, paging, read_bytes, when
from app.client import ResonanceClient


def register(cmd: Commands, systems: Any) -> None:
    """The revision commands, in the ``systems`` group."""
    rev = cmd.add("revise", "store a JSON definition or an .xfmv file as a system's next revision",
                  system_revise, systems)
    rev.add_argument("system_id", metavar="SYSTEM")
    rev.add_argument("file", type=Path, metavar="FILE")
    rev.add_argument("--options", type=Path, metavar="OPTIONS_JSON",
                     help="(.xfmv only) JSON object with name, variability, components, ahp, ...")
    lst = paging(cmd.add("revisions", "list a system's revisions, newest first", system_revisions, systems))
    lst.add_argument("system_id", metavar="SYSTEM")


def revision_option(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """``--revision N``: read that revision of the system (the current one without it)."""
    parser.add_argument("--revision", type=int, metavar="N", help="read this revision (default: the current one)")
    return parser


def checked_revision(args: argparse.Namespace) -> int | None:
    revision: int | None = getattr(args, "revision", None)
    if revision is not None and revision < 1:
        raise UsageError(f"--revision must be 1 or more, got {revision}")
    return revision


def system_revise(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    if args.file.suffix.lower() == ".xfmv":
        options = None if args.options is None else load_json(args.options)
        if options is not None and not isinstance(options, dict):
            raise UsageError(f"{args.options} must hold a JSON object")
        revised: Any = client.import_system(read_bytes(args.file), options, filename=args.file.name,
                                            system_id=args.system_id)
    else:
        if args.options is not None:
            raise UsageError("--options is for .xfmv files; put the settings in the JSON definition")
        revised = client.revise_system(args.system_id, load_object(args.file, "a FRAM system definition"))
    if o.as_json:
        o.json(revised)
        return EXIT_OK
    o.line(f"system {revised.id} ({revised.name}) is at revision {revised.revision}: "
           f"{revised.units} units, {revised.couplings} couplings")
    print_changes(o, revised.changes)
    print_reidentified(o, revised.reidentified)
    for note in getattr(revised, "defaulted", None) or []:
        o.line(f"  defaulted: {note}")
    return EXIT_OK


def _edge(e: Any) -> str:
    shared = "; ".join(e.labels)
    return f"{e.source} -> {e.target}" + (f" ({shared}: {', '.join(e.aspects)})" if shared else "")


def _delta(before: float | None, after: float | None) -> str:
    if before is None or after is None:
        return "–"
    return "0" if after == before else f"{after - before:+.4g}"


def print_changes(o: Out, changes: Any) -> None:
    """The summary line, what was added, removed or edited, and a table of the units whose indices moved."""
    o.line(f"changes: {changes.summary}")
    units, couplings = changes.units, changes.couplings
    for verb in ("added", "removed"):
        if getattr(units, verb):
            o.line(f"  units {verb}: {', '.join(getattr(units, verb))}")
    if units.edited:
        o.line("  units edited: " + ", ".join(f"{u} ({', '.join(units.edited_fields.get(u, []))})"
                                              for u in units.edited))
    for verb in ("added", "removed"):
        for e in getattr(couplings, verb):
            o.line(f"  coupling {verb}: {_edge(e)}")
    for ch in couplings.changed:
        o.line(f"  coupling changed: {ch.source} -> {ch.target} (z {ch.before.weight:g} -> {ch.after.weight:g})")
    moved = [u for u in changes.per_unit if u.changed or u.status != "unchanged"]
    rows = [(u.id, u.status, num(u.coupling_loss.before), num(u.coupling_loss.after),
             _delta(u.coupling_loss.before, u.coupling_loss.after),
             u.allocation.before, u.allocation.after, _delta(u.allocation.before, u.allocation.after))
            for u in moved]
    o.table(f"per unit (particles: a reference budget of {changes.reference_particles_per_unit} per unit, "
            "split over all units)",
            ["unit", "status", "CL before", "CL after", "ΔCL", "particles before", "particles after", "Δ"], rows)
    still = len(changes.per_unit) - len(moved)
    if still:
        o.line(f"{still} unit(s) unchanged")


def print_reidentified(o: Out, items: Any) -> None:
    if not items:
        return
    o.table("components re-identified", ["asset", "component", "unit", "particles", "disturbance scale", "note"],
            [(r.asset_id, r.component, r.unit_id or "(unbound)",
              f"{num(r.n_particles.before)} -> {num(r.n_particles.after)}",
              f"{num(r.disturbance_scale.before)} -> {num(r.disturbance_scale.after)}",
              "unit removed" if r.unit_removed else "explicit settings kept" if r.kept else "")
             for r in items])


def system_revisions(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    page = client.list_system_revisions(args.system_id, args.limit, args.offset)
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"revisions of {args.system_id} ({len(page.items)} of {page.total}, newest first)",
            ["revision", "created", "units", "couplings", "summary"],
            [(r.revision, when(r.created_at), r.units, r.couplings, r.summary) for r in page.items])
    return EXIT_OK
