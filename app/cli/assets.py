"""``resonance assets create|list|show|label|delete`` and ``resonance replay``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.cli.common import EXIT_OK, Commands, Out, load_object, num, paging, when
from app.client import ResonanceClient


def register(cmd: Commands) -> None:
    assets = cmd.group("assets", "assets")
    cmd.add("create", "create an asset from a JSON body (as POST /v1/assets; \"labels\": [\"test-record\"] "
            "marks a run-to-failure test record)", asset_create, assets).add_argument(
        "file", type=Path, metavar="FILE")
    paging(cmd.add("list", "list the assets", asset_list, assets))
    cmd.add("show", "show an asset, its components and their state", asset_show, assets).add_argument(
        "asset_id", metavar="ASSET")
    label = cmd.add("label", "set an asset's labels in place of its own (none: remove them; test-record marks "
                             "a run-to-failure test record)", asset_label, assets)
    label.add_argument("asset_id", metavar="ASSET")
    label.add_argument("labels", nargs="*", metavar="LABEL")
    cmd.add("delete", "delete an asset with its measurements", asset_delete, assets).add_argument(
        "asset_id", metavar="ASSET")
    cmd.add("replay", "rebuild an asset's sessions from its stored measurements", replay).add_argument(
        "asset_id", metavar="ASSET")


def asset_create(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    asset = client.create_asset(load_object(args.file, "the body of POST /v1/assets"))
    if o.as_json:
        o.json(asset)
    else:
        o.line(asset.id)
    return EXIT_OK


def asset_list(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    page = client.list_assets(args.limit, args.offset)
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"assets ({len(page.items)} of {page.total})", ["id", "name", "components", "fleet", "labels", "created"],
            [(a.id, a.name, ", ".join(c.id for c in a.components), a.fleet or "", ", ".join(a.labels),
              when(a.created_at)) for a in page.items])
    return EXIT_OK


def state_table(o: Out, state: Any) -> None:
    o.table("state", ["component", "life", "cycles", "crack (m)", "sd (m)", "log10 C", "m", "ESS", "particles"],
            [(c.id, c.life, num(c.cycles), num(c.crack_m.mean, 5), num(c.crack_m.sd, 3), num(c.log10_c.mean),
              num(c.m.mean), num(c.ess), c.n_particles) for c in state.components])


def asset_show(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    asset = client.read_asset(args.asset_id)
    if o.as_json:
        o.json(asset)
        return EXIT_OK
    state = client.read_asset_state(args.asset_id)
    o.line(f"{asset.name}  ({asset.id})  seed {asset.seed}"
           + (f", system {asset.system_id}" if asset.system_id else "")
           + (f", fleet {asset.fleet}" if asset.fleet else "")
           + (f", labels {', '.join(asset.labels)}" if asset.labels else ""))
    o.table("components", ["component", "method", "particles", "unit", "fleet"],
            [(c.id, c.method, c.n_particles, c.unit_id or "", c.fleet or "") for c in asset.components])
    state_table(o, state)
    return EXIT_OK


def asset_label(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    asset = client.change_asset(args.asset_id, args.labels)
    if o.as_json:
        o.json(asset)
    else:
        o.line(f"{asset.name}  ({asset.id})  labels: {', '.join(asset.labels) or 'none'}")
    return EXIT_OK


def asset_delete(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    client.delete_asset(args.asset_id)
    if o.as_json:
        o.json({"deleted": args.asset_id})
    else:
        o.line(f"deleted asset {args.asset_id}")
    return EXIT_OK


def replay(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    state = client.replay_asset(args.asset_id)
    if o.as_json:
        o.json(state)
    else:
        state_table(o, state)
    return EXIT_OK
