"""The arguments of ``resonance bridge``, apart from the bridge itself so that the command line can
list them without importing an MQTT client."""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mapping", type=Path, metavar="MAPPING",
                   help="the mapping file, TOML or YAML (.yaml, .yml; docs/bridge.md)")
    p.add_argument("--check", action="store_true",
                   help="check the mapping, and its assets against the service, then exit (0: usable)")
    p.add_argument("--log-level", default=os.environ.get("LOG_LEVEL", "INFO").upper(),
                   type=str.upper, choices=["DEBUG", "INFO", "WARNING", "ERROR"],
                   help="level of the JSON log lines on standard error (default $LOG_LEVEL or INFO)")
