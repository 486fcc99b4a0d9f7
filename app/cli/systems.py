"""``resonance systems import|list|show|coupling|export`` (and the older ``import-xfmv`` / ``export-xfmv``);
``revise`` and ``revisions`` are :mod:`app.cli.system_revisions`. ``show``, ``coupling`` and ``export``
take ``--revision N``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.cli.common import (
    EXIT_OK,
    Commands,
    Out,
    UsageError,
    load_json,
    load_object,
    num,
    paging,
    read_bytes,
    when,
    write_output,
)
from app.cli.system_revisions import checked_revision, revision_option
from app.cli.system_revisions import register as register_revisions
from app.client import ResonanceClient


def register(cmd: Commands) -> None:
    systems = cmd.group("systems", "FRAM systems")
    imp = cmd.add("import", "store a system from a JSON definition or an .xfmv file", system_import, systems)
    imp.add_argument("file", type=Path, metavar="FILE")
    imp.add_argument("--options", type=Path, metavar="OPTIONS_JSON",
                     help="(.xfmv only) JSON object with name, variability, components, ahp, ...")
    paging(cmd.add("list", "list the systems", system_list, systems))
    revision_option(cmd.add("show", "show a system and its coupling indices", system_show, systems)).add_argument(
        "system_id", metavar="SYSTEM")
    revision_option(cmd.add("coupling", "AHP weights and per-unit coupling indices", system_coupling,
                            systems)).add_argument("system_id", metavar="SYSTEM")
    exp = revision_option(cmd.add("export", "download a system as an .xfmv file", system_export, systems))
    exp.add_argument("system_id", metavar="SYSTEM")
    exp.add_argument("-o", "--output", type=Path, metavar="FILE", help="where to write it (default: standard output)")
    register_revisions(cmd, systems)

    old_imp = cmd.add("import-xfmv", "store an .xfmv file as a system (as systems import)", system_import)
    old_imp.add_argument("file", type=Path, metavar="FILE")
    old_imp.add_argument("--options", type=Path, metavar="OPTIONS_JSON")
    old_imp.set_defaults(legacy=True)
    old_exp = cmd.add("export-xfmv", "download a system as an .xfmv file (as systems export)", system_export)
    old_exp.add_argument("system_id", metavar="SYSTEM")
    old_exp.add_argument("-o", "--output", type=Path, required=True, metavar="FILE")


def system_import(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    legacy = getattr(args, "legacy", False)
    if legacy or args.file.suffix.lower() == ".xfmv":
        data = read_bytes(args.file)
        options = None if args.options is None else load_json(args.options)
        if options is not None and not isinstance(options, dict):
            raise UsageError(f"{args.options} must hold a JSON object")
        created: Any = client.import_system(data, options, filename=args.file.name)
    else:
        if args.options is not None:
            raise UsageError("--options is for .xfmv files; put the settings in the JSON definition")
        created = client.create_system(load_object(args.file, "a FRAM system definition"))
    if o.as_json or legacy:
        o.json(created)
    else:
        o.line(f"created system {created.id} ({created.name}): {created.units} units, {created.couplings} couplings")
        for note in getattr(created, "defaulted", None) or []:
            o.line(f"  defaulted: {note}")
    return EXIT_OK


def system_list(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    page = client.list_systems(args.limit, args.offset)
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"systems ({len(page.items)} of {page.total})", ["id", "name", "units", "couplings", "created"],
            [(s.id, s.name, s.units, s.couplings, when(s.created_at)) for s in page.items])
    return EXIT_OK


def coupling_table(o: Out, coupling: Any) -> None:
    o.table("coupling per unit", ["unit", "degree", "entropy", "influence", "variability", "coupling loss",
                                  "coupling index"],
            [(u.id, u.degree, num(u.entropy), num(u.influence_centrality), num(u.variability),
              num(u.coupling_loss), num(u.coupling_index)) for u in coupling.units])


def system_show(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    s = client.read_system(args.system_id, checked_revision(args))
    if o.as_json:
        o.json(s)
        return EXIT_OK
    o.line(f"{s.name}  ({s.id}, revision {s.revision})")
    if s.description:
        o.line(s.description)
    o.line(f"{s.units} units, {s.couplings} couplings, created {when(s.created_at)}")
    coupling_table(o, s.coupling)
    return EXIT_OK


def system_coupling(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    cp = client.read_system_coupling(args.system_id, checked_revision(args))
    if o.as_json:
        o.json(cp)
        return EXIT_OK
    w, cr = cp.ahp.dimension_weights, cp.ahp.consistency_ratio
    o.line(f"AHP weights: timing {w.timing:.4f}, precision {w.precision:.4f}; "
           f"consistency ratios: dimensions {cr.dimensions:.4f}, states {cr.states:.4f}")
    coupling_table(o, cp)
    return EXIT_OK


def system_export(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    data = client.export_system(args.system_id, checked_revision(args))
    write_output(o, data, args.output)
    if args.output is not None:
        o.line(f"wrote {len(data)} bytes to {args.output}")
    return EXIT_OK
