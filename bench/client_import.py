"""``python -m bench.client_import [--runs N]``: what importing the client costs (docs/client.md, "Models").

Each figure is ``python -X importtime -c "<statement>"`` in a fresh interpreter, ``--runs``
times (7 by default): the cumulative time of every module the statement imported (the
top-level entries of the report, less those of ``-c pass``: the interpreter's own start),
reported as the median and the fastest run. The rows are the client as a user imports it, the client
with its generated models (what the first answer read adds), the command line, and what
the client imported before it had models of its own (the service's schemas).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: (label, statement)
CASES = (
    ("import app.client", "import app.client"),
    ("import app.client and its models (the first answer read)", "import app.client, app.client.models"),
    ("import app.cli", "import app.cli"),
    ("import httpx (the client's one dependency)", "import httpx"),
    ("the service's schemas (what the client imported before)",
     "import app.schemas.assets, app.schemas.measurements, app.schemas.corrections, app.schemas.rul, "
     "app.schemas.history, app.schemas.fleets, app.schemas.systems, app.schemas.alerts"),
)


def _top_level(statement: str) -> dict[str, int]:
    done = subprocess.run([sys.executable, "-X", "importtime", "-c", statement], cwd=REPO, capture_output=True,
                          text=True, timeout=120, check=True)
    out: dict[str, int] = {}
    for line in done.stderr.splitlines():
        parts = line.removeprefix("import time:").split("|")
        if len(parts) == 3 and parts[1].strip().isdigit() and not parts[2].startswith("  "):
            out[parts[2].strip()] = int(parts[1])
    return out


def import_us(statement: str) -> int:
    """Microseconds spent importing what ``statement`` imports, beyond the interpreter's start."""
    start = _top_level("pass")
    return sum(us for name, us in _top_level(statement).items() if name not in start)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.client_import", description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7)
    args = parser.parse_args(argv)
    print(f"{'what':<58} {'median ms':>10} {'fastest ms':>11}")
    for label, statement in CASES:
        times = [import_us(statement) / 1000 for _ in range(args.runs)]
        print(f"{label:<58} {statistics.median(times):>10.0f} {min(times):>11.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
