"""Undeclared shifts: does the filter follow a change of growth rate nobody announced?

Protocol (the issue's, abbreviated).  The An–Choi–Kim plate of ``bench/common.py`` (true m = 3.8,
C = 1.5e-10, Δσ = 75 MPa, a0 = 10 mm, failure at 50 mm) with a correct prior (the bench's prior sds,
0.48 in log10 C and 0.2 in m, about the true values),
read with white noise σ_v = 0.2 mm.  A path's *nominal life* is the life of the true parameters
under its loads without noise; it is read every 1/40 of it.  The load steps by +30 % or −30 % at
40 % of the constant-load nominal life, which on the plate is the log-rate shift u = m·ln ρ from
then on (the gap holding the step gets ln φ, ``bench.common.log_rate_shift``); the truth is
drawn with the engine's own transition (σ_w = 0.05 included), seed ``[SEED, scenario, i]``.  Nothing
declares the step.  Constant-load paths are the control, scored at the same readings after the
would-be step, and tracked to the end of their life for the false alarms.

Each path is tracked with the settings a new component of the service gets (``new_component``,
filter seed i, N particles), every reading through the default guard (a refused one is applied
with ``force`` and counted), plus the variant's ``estimator.shift``.  Scored at the 3rd, 6th and 12th
reading after the step: median |median RUL − true RUL|/true RUL and the share of paths whose true
RUL lies in the 5–95 % interval; detection delay (readings from the first reading after the step
to the event); false alarms (events before the step, or any on a constant path).  And the update
cost at N = 10,000.  Run: ``python -m bench.undeclared_shifts [--paths 12] [--n 1000]``; not part of
``make bench`` yet.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.estimation import Estimator
from app.estimation.config import ModelConfig
from app.estimation.paris import ParisModel
from bench.common import (
    A0,
    A_CRIT,
    DELTA_SIGMA,
    REPO,
    TRUE_LOG10_C,
    TRUE_M,
    guarded_update,
    new_component,
    plate_model,
    stepped_path,
)
from bench.duty_validation import score

SEED = 3939
SIGMA_V = 0.0002
READINGS_PER_LIFE = 40
STEP_FRACTION = 0.4
SCENARIOS = {"constant": 1.0, "+30 %": 1.3, "−30 %": 0.7}
AFTER = (3, 6, 12)
#: "own": every path read every 1/40 of its own nominal life; "nominal": of the constant-load one
CADENCE = "own"
VARIANTS: dict[str, dict] = {
    "off": {},
    "cusum": {"shift": {"mode": "cusum", "jump_sd": 0.3}},
    "jump sd 0.3": {"shift": {"mode": "jump", "jump_sd": 0.3}},
    "jump sd 1": {"shift": {"mode": "jump", "jump_sd": 1.0}},
}


def model_dict() -> dict:
    """The plate with σ_v = 0.2 mm and a correct prior: the bench's prior sds about the true (log10 C, m)."""
    model = plate_model(SIGMA_V)
    model["prior"]["log10_c"]["mean"] = TRUE_LOG10_C
    model["prior"]["m"]["mean"] = TRUE_M
    return model


def _life_factor(a0: float, a1: float, m: float = TRUE_M, log10_c: float = TRUE_LOG10_C) -> float:
    """Cycles from a0 to a1 at Δσ on the plate (closed form of ∫ da/(C (Δσ√(πa))^m))."""
    k = 10.0 ** log10_c * (DELTA_SIGMA * math.sqrt(math.pi)) ** m
    p = 1.0 - m / 2.0
    return (a1 ** p - a0 ** p) / (p * k)


def _crack_at(cycles: float, m: float = TRUE_M, log10_c: float = TRUE_LOG10_C) -> float:
    k = 10.0 ** log10_c * (DELTA_SIGMA * math.sqrt(math.pi)) ** m
    p = 1.0 - m / 2.0
    return float((A0 ** p + p * k * cycles) ** (1.0 / p))


NOMINAL_LIFE = _life_factor(A0, A_CRIT)
STEP_AT = STEP_FRACTION * NOMINAL_LIFE


def nominal_life(ratio: float) -> float:
    """The noiseless life with the step ``ratio`` at STEP_AT (1: the constant-load life)."""
    if ratio == 1.0:
        return NOMINAL_LIFE
    return STEP_AT + _life_factor(_crack_at(STEP_AT), A_CRIT) / ratio ** TRUE_M


@dataclass(frozen=True)
class Path:
    cycles: np.ndarray
    truth: np.ndarray
    measured: np.ndarray
    eol: float
    gap: float
    ratio: float


def simulate(scenario: int, i: int, ratio: float, model: ParisModel, seed: int = SEED) -> Path:
    gap = (nominal_life(ratio) if CADENCE == "own" else NOMINAL_LIFE) / READINGS_PER_LIFE
    cs, tr, ys, eol = stepped_path(model, np.random.default_rng([seed, scenario, i]), gap, STEP_AT, ratio, SIGMA_V)
    return Path(np.array(cs), np.array(tr), np.array(ys), eol, gap, ratio)


def paths(n: int, seed: int = SEED) -> dict[str, list[Path]]:
    model = ParisModel(ModelConfig.model_validate(model_dict()))
    return {name: [simulate(j, i, ratio, model, seed) for i in range(n)]
            for j, (name, ratio) in enumerate(SCENARIOS.items())}


def new_estimator(method: str, seed: int, n: int, settings: dict) -> Estimator:
    model = model_dict()
    return Estimator.create(model, new_component(model, {"method": method, **settings}), n_particles=n, seed=seed)


def track(path: Path, method: str, seed: int, n: int, settings: dict, tally: list[int]) -> dict:
    """RUL scores at the readings AFTER the step, the events, and the first reading after the step."""
    first = int(np.flatnonzero(path.cycles > STEP_AT)[0])
    at = {first + k - 1: k for k in AFTER}
    whole = path.ratio == 1.0  # the control runs to the end for its false alarms
    last = len(path.cycles) - 1 if whole else min(max(at), len(path.cycles) - 1)
    est = new_estimator(method, seed, n, settings)
    out: dict = {"scores": {}, "first_after": first, "gap": path.gap}
    for k in range(last + 1):
        c = float(path.cycles[k])
        guarded_update(est, c, float(path.measured[k]), tally)
        if k in at:
            out["scores"][at[k]] = score(est.rul((0.05, 0.5, 0.95)), path.eol - c)
    out["events"] = est.shift_events
    return out


def summarise(records: Sequence[dict]) -> dict:
    hits = int(sum(r["covered"] for r in records))
    return {"err": float(np.median([r["rel"] for r in records])) if records else math.nan,
            "hits": hits, "n": len(records)}


def analyse(results: dict[str, list[dict]]) -> dict:
    """Per scenario: the scores at each AFTER, detections (delay in readings), false alarms."""
    out: dict = {}
    for name, recs in results.items():
        row: dict = {}
        for k in AFTER:
            row[k] = summarise([r["scores"][k] for r in recs if k in r["scores"]])
        false, delays = 0, []
        for r in recs:
            step_cycles = STEP_AT if name != "constant" else math.inf
            false += sum(e["cycles"] < step_cycles for e in r["events"])
            after = [e for e in r["events"] if e["cycles"] >= step_cycles]
            if after:
                first = r["first_after"]
                delays.append(round((after[0]["cycles"] - first * r["gap"] - r["gap"]) / r["gap"]) + 1)
        row["false_alarms"] = false
        row["paths"] = len(recs)
        row["delays"] = delays
        row["ratios"] = [round(e["ratio"], 2) for r in recs for e in r["events"][:1]]
        out[name] = row
    return out


def run(n_paths: int, n: int, methods: Sequence[str], variants: Sequence[str], seed: int = SEED) -> dict:
    ps = paths(n_paths, seed)
    report: dict = {}
    for method in methods:
        for variant in variants:
            t0 = time.perf_counter()
            tally = [0, 0]
            results = {name: [track(p, method, i, n, VARIANTS[variant], tally) for i, p in enumerate(group)]
                       for name, group in ps.items()}
            report[f"{method} / {variant}"] = analyse(results) | {"refused": tally,
                                                                  "seconds": time.perf_counter() - t0}
            print(f"   {method} / {variant}: {time.perf_counter() - t0:.0f} s", flush=True)
    return report


def false_alarms(n_paths: int, method: str, variant: str, n: int, seed: int = SEED) -> tuple[int, int]:
    """(events, paths) over ``n_paths`` more constant-load paths (seed ``[seed, 9, i]``), each tracked to the end."""
    model = ParisModel(ModelConfig.model_validate(model_dict()))
    events = 0
    for i in range(n_paths):
        p = simulate(9, i, 1.0, model, seed)
        events += len(track(p, method, 100 + i, n, VARIANTS[variant], [0, 0])["events"])
    return events, n_paths


def update_cost(n: int = 10_000, variants: Sequence[str] = ("off", "cusum", "jump sd 1"), repeats: int = 3) -> dict:
    """Mean seconds per update of coupling_aware at N = ``n`` on a +30 % path (best of ``repeats``)."""
    model = ParisModel(ModelConfig.model_validate(model_dict()))
    p = simulate(1, 0, SCENARIOS["+30 %"], model)
    out = {}
    for v in variants:
        best = math.inf
        for r in range(repeats):
            est = new_estimator("coupling_aware", r, n, VARIANTS[v])
            t0 = time.perf_counter()
            for c, y in zip(p.cycles, p.measured, strict=True):
                est.update(float(c), float(y), force=True)
            best = min(best, (time.perf_counter() - t0) / len(p.cycles))
        out[v] = best
    return out


def table(report: dict) -> str:
    lines = ["| method / variant | +30 %: 6 after | +30 %: 12 after | −30 %: 6 after | −30 %: 12 after "
             "| constant: 6 after | constant: 12 after | delay +30 / −30 (readings, median) "
             "| false alarms per constant path |",
             "|---|---|---|---|---|---|---|---|---|"]
    for key, row in report.items():
        cells = []
        for name in ("+30 %", "−30 %", "constant"):
            for k in AFTER:
                s = row[name][k]
                cells.append(f"{100 * s['err']:.1f} % ({s['hits']}/{s['n']})")
        delays = []
        for name in ("+30 %", "−30 %"):
            d = row[name]["delays"]
            delays.append(f"{np.median(d):.0f} ({len(d)}/{row[name]['paths']})" if d else f"– (0/{row[name]['paths']})")
        fa = row["constant"]["false_alarms"] / row["constant"]["paths"]
        cells.append(" / ".join(delays))
        cells.append(f"{fa:.2f}")
        lines.append(f"| {key} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", type=int, default=12)
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--methods", nargs="+", default=["coupling_aware", "pf"])
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS))
    ap.add_argument("--cost", action="store_true", help="also time an update at N = 10,000")
    ap.add_argument("--control-paths", type=int, default=0, help="more constant paths for the false alarms")
    ap.add_argument("--seed", type=int, default=SEED, help="path seed (another one for tuning)")
    ap.add_argument("--out", default=str(REPO / "bench" / "out" / "undeclared_shifts.json"))
    args = ap.parse_args()
    report = run(args.paths, args.n, args.methods, args.variants, args.seed)
    print(table(report))
    for key, row in report.items():
        print(key, "refused", row["refused"], "ratios +30:", row["+30 %"]["ratios"], "−30:", row["−30 %"]["ratios"])
    if args.control_paths:
        for key in list(report):
            method, variant = key.split(" / ")
            report[key]["more_controls"] = false_alarms(args.control_paths, method, variant, args.n, args.seed)
            print(key, "false alarms on more constant paths (events, paths):", report[key]["more_controls"])
    if args.cost:
        cost = update_cost()
        report["cost"] = cost
        print("update seconds at N = 10,000:", {k: f"{v * 1e3:.2f} ms" for k, v in cost.items()},
              "ratios:", {k: f"{v / cost['off']:.2f}" for k, v in cost.items()})
    from pathlib import Path as _P
    _P(args.out).parent.mkdir(parents=True, exist_ok=True)
    _P(args.out).write_text(json.dumps(report, indent=1, default=str))


if __name__ == "__main__":
    main()
