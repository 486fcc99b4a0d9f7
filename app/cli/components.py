"""``resonance components rebind``: bind a component to another unit of its system, or unbind it (SPEC §8.1)."""

from __future__ import annotations

import argparse

from app.cli.common import EXIT_OK, Commands, Out, UsageError, num
from app.cli.system_revisions import print_reidentified
from app.client import ResonanceClient


def register(cmd: Commands) -> None:
    components = cmd.group("components", "an asset's components: rebind one to another unit")
    rb = cmd.add("rebind", "bind a component to another unit (or unbind it): the asset's coupled components "
                           "take the new allocation from their clock on", rebind, components)
    rb.add_argument("asset_id", metavar="ASSET")
    rb.add_argument("component", metavar="COMPONENT")
    rb.add_argument("unit_id", nargs="?", metavar="UNIT_ID", help="the unit of the asset's system to bind it to")
    rb.add_argument("--unbind", action="store_true", help="bind it to no unit (instead of UNIT_ID)")
    rb.add_argument("--system", dest="system_id", metavar="SYSTEM_ID",
                    help="move the asset to this system (while no other component of it is bound to a unit)")


def rebind(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    if args.unbind == (args.unit_id is not None):
        raise UsageError("give a UNIT_ID or --unbind (one of them)")
    rebound = client.rebind_component(args.asset_id, args.component, None if args.unbind else args.unit_id,
                                      system_id=args.system_id)
    if o.as_json:
        o.json(rebound)
        return EXIT_OK
    where = f"unit {args.unit_id}" + (f" of system {args.system_id}" if args.system_id else "")
    o.line(f"{args.component} of {args.asset_id} " + ("unbound from its unit" if args.unbind else f"bound to {where}"))
    print_reidentified(o, rebound.reidentified)
    s = rebound.state
    o.line(f"{s.id}: {s.n_particles} particles from {num(s.as_of_cycles if s.as_of_cycles is not None else s.cycles)} "
           f"cycles on, crack {num(s.crack_m.mean, 5)} m (sd {num(s.crack_m.sd, 3)})")
    return EXIT_OK
