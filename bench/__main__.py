"""``python -m bench [--quick] [--only SECTION ...]``: run the benchmarks, print the tables and one
summary line per figure, and write docs/benchmarks.md and docs/img/*.png (a quick run writes
bench/out/ instead, so the published full report is never replaced by a short one).

Sections run one after another (never in parallel, so timings do not compete): engine speed,
service speed, session persistence (the log-structured design against a snapshot per write),
dashboard page loads, worst-case requests, ProgPy side by side, synthetic
accuracy, real data, fleet learning (leave-one-out), fleet size (synthetic), changing duty, reconfiguration
(a system revision and a repair, SPEC §8), undeclared shifts (``estimator.shift``, issue 39), the plant
bridge (mosquitto → ``resonance bridge`` → the service, issue 36; skipped without mosquitto).
"""

from __future__ import annotations

import argparse
import datetime as dt
import shlex
import sys
import tempfile
import time
import warnings
from pathlib import Path

from bench import report
from bench.common import DOCS, OUTPUT, REPO, Section, machine_info

SECTIONS = ("engine", "service", "sessions", "dashboard", "worst", "progpy", "synthetic", "real", "fleet", "fleetsize",
            "duty", "reconfig", "shifts", "bridge")


def _load(name: str):
    from bench import (
        bridge,
        dashboard,
        duty_validation,
        engine_speed,
        fleet_loo,
        fleet_size,
        progpy_compare,
        real_data,
        reconfiguration,
        service,
        sessions,
        synthetic,
        undeclared_shifts,
        worst_case,
    )

    return {"engine": engine_speed, "service": service, "sessions": sessions, "dashboard": dashboard,
            "worst": worst_case,
            "progpy": progpy_compare,
            "synthetic": synthetic, "real": real_data, "fleet": fleet_loo,
            "fleetsize": fleet_size, "duty": duty_validation, "reconfig": reconfiguration,
            "shifts": undeclared_shifts, "bridge": bridge}[name]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small repetitions (< 5 minutes)")
    ap.add_argument("--only", nargs="+", choices=SECTIONS, help="run only these sections")
    ap.add_argument("--no-write", action="store_true", help="print only; write no report")
    ap.add_argument("--out", type=Path, default=None,
                    help="report folder (default docs/, or bench/out/ with --quick)")
    args = ap.parse_args(argv)
    OUTPUT["dir"] = args.out or (REPO / "bench" / "out" if args.quick else DOCS)
    if args.no_write:  # figures still get drawn (the sections make them); keep them out of the report
        scratch = tempfile.TemporaryDirectory(prefix="resonance-bench-")
        OUTPUT["dir"] = Path(scratch.name)
    warnings.filterwarnings("ignore", category=RuntimeWarning, module="progpy|filterpy|scipy")
    info = machine_info()
    started = dt.datetime.now(dt.timezone.utc)
    t_all = time.perf_counter()
    sections: list[Section] = []
    for name in args.only or SECTIONS:
        print(f"== {name} ...", flush=True)
        t0 = time.perf_counter()
        sec = _load(name).run(args.quick)
        sec.seconds = time.perf_counter() - t0
        sections.append(sec)
        print(sec.body.replace("\n\n", "\n"), flush=True)
        print(f"-- {name}: {sec.seconds:.0f} s", flush=True)
    wall = time.perf_counter() - t_all
    command = ".venv/bin/python -m bench" + ("".join(" " + shlex.quote(a) for a in (argv or sys.argv[1:])))
    print("\n== summary (one line per figure)")
    for sec in sections:
        for line in sec.summary:
            print("  " + line)
    print(f"== wall time {wall / 60:.1f} min")
    if not args.no_write:
        path = report.write(sections, info, started, command, wall, args.quick)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
