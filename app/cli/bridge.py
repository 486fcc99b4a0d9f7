"""``resonance bridge MAPPING.toml``: the plant-data bridge (app.bridge, docs/bridge.md), a long-running
process of its own. Its service URL and key come from the mapping, not from ``--url`` and ``--key``."""

from __future__ import annotations

import argparse
import sys

from app.cli.common import Commands


def register(cmd: Commands) -> None:
    help_ = "run the plant-data bridge: MQTT topics into the service (docs/bridge.md)"
    p = cmd.sub.add_parser("bridge", help=help_, description=(
        "Subscribe to the MQTT topics of MAPPING.toml and post their readings to the service, each "
        "acknowledged to the broker only once stored or queued on disk (docs/bridge.md). Needs the "
        "'bridge' extra (pip install -e '.[bridge]')."))
    # imported on use only: the other commands need no MQTT client
    from app.bridge.arguments import add_arguments

    add_arguments(p)
    p.set_defaults(handler=None, local_command=run_bridge)


def run_bridge(args: argparse.Namespace) -> int:
    try:
        from app.bridge.run import run
    except ImportError as exc:
        print(f"resonance bridge: {exc}; install the bridge's dependencies: pip install -e '.[bridge]'",
              file=sys.stderr)
        return 2
    return int(run(args))
