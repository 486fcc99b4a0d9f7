"""Changing duty (SPEC §7): does a declared load change keep the RUL as good as under a constant load?

Protocol.  The An–Choi–Kim plate of ``bench/common.py`` (true m = 3.8, C = 1.5e-10, Δσ = 75 MPa,
a0 = 10 mm, failure at 50 mm, the same priors), read every :data:`READ_EVERY` cycles with white
noise σ_v = :data:`SIGMA_V`.  On the infinite plate ΔK = Δσ·√(πa), so a load step by ρ from cycle
N_s on multiplies the rate by ρ^m: the truth is drawn with the engine's own transition
(increment noise σ_w = 0.05 included) with the log-rate shift u = m·ln ρ over every gap after the
step, and over the gap that holds it u = ln φ with φ = (n_before + n_after·ρ^m)/ΔN, the rate the
SPEC §7.1 transition gives that gap.  The truth never uses the engine's load-history code.

1. **A load step during the observed life.**  Path i is drawn three times from one random stream
   (seed ``[SEED, 1, i]``): at constant load (the control), with a step of +30 % and with one of
   −30 %, both at N_s = f_i × the control's life, f_i ~ U(0.4, 0.6) from the seeded generator
   ``[SEED, 11]``.  The three share every reading before the step (common random numbers), so a
   difference between them is the step's.  Each is tracked by every method (filter seed i, the
   settings a new component of the service gets, N = :data:`N_PARTICLES`), with the step
   **declared** (``set_loads([(N_s, ρ)])`` as soon as the readings reach it) and **undeclared**
   (no load record).  The RUL is asked at the last reading at or before 50, 75 and 90 % of the
   path's true life.  A declared step still ahead of that reading (the +30 % paths at 50 % of
   their life, some at 75 %) is declared as the future duty ``[(N_s − now) cycles at Δσ, then
   ρ·Δσ until failure]``: a planned change is known to whoever declares it, and a load record
   in the future would move the component's clock (SPEC §7.4).  Undeclared, the RUL assumes the
   default duty (the latest load, here always Δσ).
2. **A load change after the forecast.**  Path i (seed ``[SEED, 2, i]``) is read up to a forecast
   reading t_f, the last at or before g_i × its constant-load life, g_i ~ U(0.3, 0.5); the load
   then rises by +20 % at t_f + d_i × that life, d_i ~ U(0.1, 0.3) (generator ``[SEED, 12]``),
   so the filter sees only constant-load readings.  The RUL at t_f is asked with the true future
   duty ``[(N_s − t_f) at Δσ, then 1.2·Δσ]`` and with the default duty (Δσ until failure); the
   default-duty forecast is also scored against the same path left at constant load (it shares every
   reading up to t_f): the filter's own calibration there when the duty it assumes is right.
3. **Controls for the misses** (they do not enter the bounds): the constant-load control paths again
   with the joint Liu–West kernel, for the methods that use a kernel; and, for ``resample_move``, a whole
   life at :data:`CONTROL_LOW_LOAD` × Δσ with the model created at that load (no load history; a life
   about as long as the −30 % paths'), seed ``[SEED, 3, i]``.  The signed error ln(median/true) and the
   posterior mean of m are kept with every record.

Every reading goes through the default guard; a refused one is counted and applied with ``force``
(:func:`bench.common.guarded_update`).  Metrics: median |median RUL − true RUL| / true RUL and the
share of paths whose true RUL lies in the 5–95 % RUL interval (quadrature RUL, ``Estimator.rul``).
Bounds: (a) declared, the median error is at most :data:`ERROR_FACTOR` × the constant-load one,
per method, direction and stage; (b) declared, the 90 % coverage is within :data:`COVERAGE` at
every stage; (c) with the true future duty, the coverage is within :data:`COVERAGE`.  A miss is
printed with the numbers, and the section's closing paragraphs (generated from the run's own numbers)
say what the controls make of it; nothing is tuned to pass.  Run: ``python -m bench.duty_validation
[--quick]``.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.estimation import Estimator
from app.estimation.config import ModelConfig
from app.estimation.duty import Duty, DutyBlock, reference_load
from app.estimation.methods.registry import METHODS as METHOD_CLASSES
from app.estimation.paris import ParisModel
from bench import duty_speed
from bench.common import (
    DELTA_SIGMA,
    DOCS,
    METHODS,
    OUTPUT,
    REPO,
    TRUE_M,
    Section,
    fmt,
    guarded_update,
    new_component,
    plate_model,
    pyplot,
    savefig,
    stepped_path,
    table,
)

SEED = 2027
#: σ_v of the readings (m): the 0.5 mm of the duty filter's tests (tests/estimation/test_duty_filter.py),
#: between the two calibration scenarios' 1 mm and 0.2 mm.
SIGMA_V = 0.0005
READ_EVERY = 100.0
N_PARTICLES = 1000
PATHS, QUICK_PATHS = 160, 8
QUICK_METHODS = ("pf", "coupling_aware")
DEFAULT_METHOD = "coupling_aware"
#: Fractions of a path's true life at which the RUL is asked (the last reading at or before each).
STAGES = (0.5, 0.75, 0.9)
#: Load steps during the observed life (ratio to the creation load) and where they fall.
STEPS = {"+30 %": 1.3, "−30 %": 0.7}
STEP_WINDOW = (0.4, 0.6)
#: The load change after the forecast: its ratio, the forecast point and the delay (fractions of life).
FUTURE_RATIO = 1.2
FORECAST_WINDOW = (0.3, 0.5)
DELAY_WINDOW = (0.1, 0.3)
#: Bounds: the declared error at most this × the constant-load one; 90 % coverage within this range.
ERROR_FACTOR = 1.2
COVERAGE = (0.85, 0.97)
BOOTSTRAP = 2000
KIND = "delta_sigma_mpa"
#: Controls for the misses: the load of a whole-life constant-load control (0.8^-3.8 ≈ 2.3 × the creation
#: load's life, about as long as the −30 % paths'), and the methods it runs for (the kernel-free one, whose
#: coverage falls on those paths).
CONTROL_LOW_LOAD = 0.8
LONG_LIFE_METHODS = ("resample_move",)


# ------------------------------------------------------------------------------- the truth
@dataclass(frozen=True)
class DutyPath:
    """One true path: reading cycles, true and measured cracks, life, and its load step (if any)."""

    cycles: np.ndarray
    truth: np.ndarray
    measured: np.ndarray
    eol: float
    step_at: float = math.inf
    ratio: float = 1.0


def model_dict(load: float = DELTA_SIGMA) -> dict:
    """The plate's component model with σ_v = :data:`SIGMA_V`, created at ``load`` (MPa)."""
    return plate_model(SIGMA_V) | {"load": {KIND: load}}


def _model(load: float = DELTA_SIGMA) -> ParisModel:
    return ParisModel(ModelConfig.model_validate(model_dict(load)))


def simulate(seed: Sequence[int], step_at: float = math.inf, ratio: float = 1.0,
             model: ParisModel | None = None) -> DutyPath:
    """A true path from seed ``seed`` (crossing of a_crit interpolated in its gap, as ``simulate_path``).

    One transition draw and one measurement draw per gap, whatever the step: the same seed gives
    the same readings before the step for every ratio.
    """
    cs, tr, ys, eol = stepped_path(model or _model(), np.random.default_rng(list(seed)), READ_EVERY, step_at,
                                   ratio, SIGMA_V)
    return DutyPath(np.array(cs), np.array(tr), np.array(ys), eol, step_at, ratio)


def step_paths(n: int) -> list[dict[str, DutyPath]]:
    """Per path: the control ("constant") and the ±30 % steps at the same fraction of the control's life."""
    model = _model()
    fractions = np.random.default_rng([SEED, 11]).uniform(*STEP_WINDOW, size=n)
    out = []
    for i, f in enumerate(fractions):
        const = simulate((SEED, 1, i), model=model)
        step_at = float(round(f * const.eol))
        out.append({"constant": const} | {name: simulate((SEED, 1, i), step_at, ratio, model)
                                          for name, ratio in STEPS.items()})
    return out


def future_paths(n: int) -> list[tuple[DutyPath, float, float]]:
    """Per path: (the path with its +20 % change after the forecast, the forecast reading's cycles, the life
    of the same path at constant load, which shares every reading up to the forecast)."""
    model = _model()
    draws = np.random.default_rng([SEED, 12]).uniform(size=(n, 2))
    forecast = FORECAST_WINDOW[0] + draws[:, 0] * (FORECAST_WINDOW[1] - FORECAST_WINDOW[0])
    delay = DELAY_WINDOW[0] + draws[:, 1] * (DELAY_WINDOW[1] - DELAY_WINDOW[0])
    out = []
    for i in range(n):
        const = simulate((SEED, 2, i), model=model)
        t_f = float(const.cycles[const.cycles <= forecast[i] * const.eol][-1])
        step_at = float(round(t_f + delay[i] * const.eol))
        out.append((simulate((SEED, 2, i), step_at, FUTURE_RATIO, model), t_f, const.eol))
    return out


# ---------------------------------------------------------------------------- the tracking
def score(rul: dict, true_rul: float) -> dict:
    """|relative error| of the median and whether the 5–95 % interval holds the truth (None: +inf)."""
    q = rul["rul_cycles"]["quantiles"]
    lo, med, hi = (math.inf if q[k] is None else q[k] for k in ("0.05", "0.5", "0.95"))
    return {"rel": abs(med - true_rul) / true_rul, "covered": bool(lo <= true_rul <= hi),
            "log_err": math.log(med / true_rul) if med > 0.0 else -math.inf, "width": (hi - lo) / true_rul}


def step_duty(ref: float, now: float, step_at: float, ratio: float) -> Duty:
    """The creation load until ``step_at``, then ``ratio`` × it until failure, from ``now``."""
    return Duty((DutyBlock(step_at - now, load=ref), DutyBlock(None, load=ratio * ref)), KIND)


def new_estimator(method: str, seed: int, n: int, model: dict | None = None, **settings) -> Estimator:
    """The estimator a new component of the service gets (``settings`` added to its configuration)."""
    model = model or model_dict()
    return Estimator.create(model, new_component(model, {"method": method, **settings}), n_particles=n, seed=seed)


def track(path: DutyPath, method: str, seed: int, n: int, declared: bool, tally: list[int],
          model: dict | None = None, **settings) -> list[dict]:
    """One record per stage: the RUL at the last reading at or before each fraction of the true life,
    with the signed log error ln(median/true) and the posterior mean of m."""
    at: dict[int, list[float]] = {}
    for f in STAGES:
        at.setdefault(int(np.flatnonzero(path.cycles <= f * path.eol)[-1]), []).append(f)
    est = new_estimator(method, seed, n, model, **settings)
    ref = reference_load(est.model, KIND)
    out, set_ = [], False
    for k in range(max(at) + 1):
        c = float(path.cycles[k])
        if declared and not set_ and path.step_at <= c:
            est.set_loads([(path.step_at, path.ratio)])
            set_ = True
        guarded_update(est, c, float(path.measured[k]), tally)
        if k in at:
            ahead = declared and path.step_at > c
            rul = est.rul((0.05, 0.5, 0.95), duty=step_duty(ref, c, path.step_at, path.ratio) if ahead else None)
            m_hat = est.state()["m"]["mean"]
            for f in at[k]:
                out.append(score(rul, path.eol - c) | {"stage": f, "ahead": path.step_at > c, "m": m_hat})
    return out


def forecast(path: DutyPath, t_f: float, const_eol: float, method: str, seed: int, n: int,
             tally: list[int]) -> dict[str, dict]:
    """The RUL at ``t_f`` under the default duty and under the true future duty; and, as the control, the
    default duty's RUL against the same path left at constant load (``const_eol``: its life)."""
    est = new_estimator(method, seed, n)
    for c, y in zip(path.cycles, path.measured, strict=True):
        if c > t_f:
            break
        guarded_update(est, float(c), float(y), tally)
    ref = reference_load(est.model, KIND)
    true_rul = path.eol - t_f
    default = est.rul((0.05, 0.5, 0.95))
    return {"control": score(default, const_eol - t_f), "default": score(default, true_rul),
            "true duty": score(est.rul((0.05, 0.5, 0.95), duty=step_duty(ref, t_f, path.step_at, path.ratio)),
                               true_rul)}


# ------------------------------------------------------------------------------ statistics
def summarise(records: Sequence[dict]) -> dict:
    """Median |relative error|, coverage, and the counts behind the coverage."""
    hits = int(sum(r["covered"] for r in records))
    return {"err": float(np.median([r["rel"] for r in records])), "cov": hits / len(records), "hits": hits,
            "n": len(records)}


def coverage_text(s: dict) -> str:
    """A coverage with the counts it comes from: ``0.975 (39/40)``."""
    return f"{s['cov']:.3f} ({s['hits']}/{s['n']})"


def median_ratio(num: Sequence[float], den: Sequence[float], rng: np.random.Generator,
                 reps: int = BOOTSTRAP) -> tuple[float, float, float]:
    """median(num)/median(den) and its 90 % bootstrap interval (paths resampled independently)."""
    x, y = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    bx = np.median(x[rng.integers(0, x.size, (reps, x.size))], axis=1)
    by = np.median(y[rng.integers(0, y.size, (reps, y.size))], axis=1)
    lo, hi = np.quantile(bx / by, [0.05, 0.95])
    return float(np.median(x) / np.median(y)), float(lo), float(hi)


CASES = ("constant",) + tuple(f"{s} {d}" for s in STEPS for d in ("declared", "undeclared"))


def measure(n_paths: int, methods: Sequence[str], n: int = N_PARTICLES) -> dict:
    """All records: ``steps[(case, method)]`` lists of stage records, ``future[method]``, refusals, seconds."""
    t0 = time.perf_counter()
    paths = step_paths(n_paths)
    later = future_paths(n_paths)
    steps: dict = {(c, m): [] for c in CASES for m in methods}
    future: dict = {m: {"control": [], "default": [], "true duty": []} for m in methods}
    refused = {key: [0, 0] for key in CASES + ("future", "controls")}
    low = model_dict(CONTROL_LOW_LOAD * DELTA_SIGMA)
    low_paths = [simulate((SEED, 3, i), model=_model(CONTROL_LOW_LOAD * DELTA_SIGMA)) for i in range(n_paths)]
    controls: dict = {}
    for m in methods:
        for i, p in enumerate(paths):
            steps["constant", m] += track(p["constant"], m, i, n, False, refused["constant"])
            for s in STEPS:
                for d in ("declared", "undeclared"):
                    steps[f"{s} {d}", m] += track(p[s], m, i, n, d == "declared", refused[f"{s} {d}"])
        for i, (p, t_f, const_eol) in enumerate(later):
            for duty, rec in forecast(p, t_f, const_eol, m, i, n, refused["future"]).items():
                future[m][duty].append(rec)
        if METHOD_CLASSES[m].use_kernel:  # the constant-load control again, with the joint Liu–West kernel
            controls["joint kernel", m] = [r for i, p in enumerate(paths)
                                           for r in track(p["constant"], m, i, n, False, refused["controls"],
                                                          liu_west="joint")]
        if m in LONG_LIFE_METHODS:  # a whole life at a lower load, created at that load: long, no load history
            controls["long life", m] = [r for i, p in enumerate(low_paths)
                                        for r in track(p, m, i, n, False, refused["controls"], low)]
        print(f"   duty: {m} done ({time.perf_counter() - t0:.0f} s)", flush=True)
    ahead = {(s, f): float(np.mean([r["ahead"] for r in steps[f"{s} declared", methods[0]] if r["stage"] == f]))
             for s in STEPS for f in STAGES}
    lives = {name: float(np.median([p[name].eol for p in paths])) for name in ("constant", *STEPS)}
    delays = [p.step_at - t_f for p, t_f, _ in later]
    lives["long life"] = float(np.median([p.eol for p in low_paths]))
    return {"steps": steps, "future": future, "controls": controls, "refused": refused, "ahead": ahead,
            "lives": lives,
            "paths": paths, "delays": delays, "methods": tuple(methods), "n_paths": n_paths, "n": n,
            "seconds": time.perf_counter() - t0}


def stage_summary(res: dict) -> dict:
    """{(case, method, stage): summary}."""
    return {(c, m, f): summarise([r for r in res["steps"][c, m] if r["stage"] == f])
            for c in CASES for m in res["methods"] for f in STAGES}


def bound_checks(res: dict, agg: dict) -> tuple[list[list], dict[str, list[dict]]]:
    """Rows of the bounds table and, per bound ("a", "b", "c"), the cells that miss it ("cells": all of them)."""
    rng = np.random.default_rng([SEED, 99])
    rows: list[list] = []
    misses: dict[str, list[dict]] = {"a": [], "b": [], "c": [], "cells": []}
    lo, hi = COVERAGE
    for m in res["methods"]:
        for s in STEPS:
            for f in STAGES:
                decl = [r["rel"] for r in res["steps"][f"{s} declared", m] if r["stage"] == f]
                const = [r["rel"] for r in res["steps"]["constant", m] if r["stage"] == f]
                ratio, r_lo, r_hi = median_ratio(decl, const, rng)
                cov = agg[f"{s} declared", m, f]["cov"]
                ok_a, ok_b = ratio <= ERROR_FACTOR, lo <= cov <= hi
                rows.append([f"`{m}`", s, f"{int(100 * f)} %", f"{agg[f'{s} declared', m, f]['err']:.3f}",
                             f"{agg['constant', m, f]['err']:.3f}", f"{ratio:.3f} ({r_lo:.2f}–{r_hi:.2f})",
                             "holds" if ok_a else "**missed**", coverage_text(agg[f"{s} declared", m, f]),
                             coverage_text(agg["constant", m, f]), "holds" if ok_b else "**missed**"])
                cell = {"method": m, "step": s, "stage": f, "ratio": ratio, "ratio_lo": r_lo, "cov": cov}
                misses["cells"].append(cell)
                if not ok_a:
                    misses["a"].append(cell)
                if not ok_b:
                    misses["b"].append(cell)
        fut = summarise(res["future"][m]["true duty"])
        if not lo <= fut["cov"] <= hi:
            misses["c"].append({"method": m, "cov": fut["cov"]})
    return rows, misses


def _cell(c: dict) -> str:
    return f"`{c['method']}` {c['step']} at {int(100 * c['stage'])} %"


def verdict_lines(misses: dict[str, list[dict]], cells: int, methods: int) -> list[str]:
    """One line per bound: holds everywhere, or where it is missed and by how much."""
    lo, hi = COVERAGE
    out = []
    a = misses["a"]
    out.append(f"* (a) declared error ≤ {ERROR_FACTOR} × the constant-load error: "
               + ("holds in every cell." if not a else
                  f"**missed in {len(a)} of {cells} cells**: " + "; ".join(
                      f"{_cell(c)} {c['ratio']:.3f} (bootstrap lower end {c['ratio_lo']:.2f})" for c in a) + "."))
    b = misses["b"]
    over = [c for c in b if c["cov"] > hi]
    under = [c for c in b if c["cov"] < lo]
    text = f"* (b) declared 90 % coverage in {lo:.2f}–{hi:.2f} at every stage: "
    if not b:
        text += "holds in every cell."
    else:
        text += f"**missed in {len(b)} of {cells} cells**"
        if over:
            text += (f"; above {hi:.2f} (intervals too wide) in {len(over)}: " + ", ".join(
                dict.fromkeys(f"`{c['method']}`" for c in over)) + " "
                + f"({_span([c['cov'] for c in over])})")
        if under:
            text += f"; below {lo:.2f} (too narrow) in {len(under)}: " + ", ".join(
                f"{_cell(c)} {c['cov']:.3f}" for c in under)
        text += "."
    out.append(text)
    c = misses["c"]
    out.append(f"* (c) coverage with the true future duty in {lo:.2f}–{hi:.2f}: "
               + ("holds for every method." if not c else
                  f"**missed for {len(c)} of {methods} methods**: "
                  + ", ".join(f"`{x['method']}` {x['cov']:.3f}" for x in c) + "."))
    return out


def _span(values: Sequence[float], digits: int = 3) -> str:
    """``lo–hi`` of ``values`` (``lo to hi`` when a bound is negative; one number when they agree)."""
    lo, hi = (f"{x:.{digits}f}" for x in (min(values), max(values)))
    if lo == hi:
        return lo
    return f"{lo} to {hi}" if lo.startswith("-") or hi.startswith("-") else f"{lo}–{hi}"


def _records(res: dict, key: tuple, stage: float) -> list[dict]:
    source = res["controls"] if key[0] in ("joint kernel", "long life") else res["steps"]
    return [r for r in source[key] if r["stage"] == stage]


def bias_rows(res: dict) -> list[list]:
    """Per method and stage: the signed median log error ln(median/true) and the mean m̂, by case."""
    cases = ("constant", "+30 % declared", "−30 % declared")
    rows = []
    for m in res["methods"]:
        for f in STAGES:
            recs = {c: _records(res, (c, m), f) for c in cases}
            rows.append([f"`{m}`", f"{int(100 * f)} %"]
                        + [f"{float(np.median([r['log_err'] for r in recs[c]])):+.3f}" for c in cases]
                        + [f"{float(np.mean([r['m'] for r in recs[c]])):.3f}" for c in cases])
    return rows


def control_rows(res: dict) -> list[list]:
    rows = []
    for (name, m), recs in res["controls"].items():
        label = "joint Liu–West kernel, constant load" if name == "joint kernel" else (
            f"whole life at {CONTROL_LOW_LOAD:g}·Δσ, no load history")
        cells = []
        for f in STAGES:
            s = summarise([r for r in recs if r["stage"] == f])
            cells += [f"{s['err']:.3f}", coverage_text(s)]
        rows.append([f"`{m}`", label] + cells)
    return rows


def interpretation(res: dict, agg: dict, misses: dict[str, list[dict]]) -> str:
    """What the numbers of this run say, in the run's own numbers (nothing here is typed in by hand)."""
    methods = res["methods"]
    lo, hi = COVERAGE
    cells = [(m, f) for m in methods for f in STAGES]
    decl = [agg[f"{s} declared", m, f]["err"] for s in STEPS for m, f in cells]
    und = [agg[f"{s} undeclared", m, f]["err"] for s in STEPS for m, f in cells]
    und_cov = [agg[f"{s} undeclared", m, f]["cov"] for s in STEPS for m, f in cells]
    const = [agg["constant", m, f]["err"] for m, f in cells]
    parts = [f"**What it says.** Declaring the load is what keeps the forecast: over the methods and stages the "
             f"declared median error is {_span(decl)}, against {_span(const)} at constant load and {_span(und)} "
             f"undeclared (undeclared coverage {_span(und_cov, 2)}). Undeclared, only the disturbance of `pf_upi` and "
             "`coupling_aware` can take up the step (SPEC §7.3): at 90 % of life their undeclared errors are "
             + ", ".join(f"`{m}` {agg[f'{s} undeclared', m, 0.9]['err']:.3f} ({s})" for m in methods
                         if m in ("pf_upi", "coupling_aware") for s in STEPS)
             + (" against `pf`'s " + ", ".join(f"{agg[f'{s} undeclared', 'pf', 0.9]['err']:.3f} ({s})"
                                                for s in STEPS) if "pf" in methods else "") + "."]
    if misses["a"]:
        m_hat = [float(np.mean([r["m"] for r in _records(res, ("+30 % declared", m), 0.9)])) for m in methods]
        b_const = [float(np.median([r["log_err"] for r in _records(res, ("constant", m), 0.75)])) for m in methods]
        b_up = [float(np.median([r["log_err"] for r in _records(res, ("+30 % declared", m), 0.75)]))
                for m in methods]
        b_down = [float(np.median([r["log_err"] for r in _records(res, ("−30 % declared", m), 0.75)]))
                  for m in methods]
        fast = STEPS["+30 %"] ** (float(np.mean(m_hat)) - TRUE_M) - 1.0
        by_step = {st: [c["ratio"] for c in misses["cells"] if c["step"] == st] for st in STEPS}
        steps_missed = list(dict.fromkeys(c["step"] for c in misses["a"]))
        noisy = sum(c["ratio_lo"] < 1.0 for c in misses["a"])
        spread = ("the 90 % bootstrap interval of every one of these ratios lies above 1" if noisy == 0 else
                  f"the 90 % bootstrap interval of {noisy} of these {len(misses['a'])} ratios reaches below 1")
        text = (f"Bound (a) is missed in {len(misses['a'])} cells, at {' and '.join(steps_missed)}; {spread}. "
                "Likely reason: a declared load "
                "scales each particle's rate by ρ^m_i, so a forecast at a load the component has not run at "
                "rests on m itself, and a history at one load pins the log10 C–m ridge rather than m: at 90 % of "
                f"life the posterior mean of m on the +30 % paths is {_span(m_hat)} (true {TRUE_M}, prior mean "
                f"4.0), and with it the +30 % load is forecast about {100 * fast:.0f} % too fast.")
        if np.mean(m_hat) > TRUE_M and np.median(b_const) < 0:
            text += (" That is the direction in which the filters already err at constant load (signed median "
                     f"ln(median/true) at 75 % of life {_span(b_const)}): after a rise the two add "
                     f"({_span(b_up)} at +30 %), after a fall they partly cancel ({_span(b_down)} at −30 %); "
                     f"{sum(x > 1.0 for x in by_step['+30 %'])} of the {len(by_step['+30 %'])} +30 % error ratios "
                     f"are above 1, {sum(x < 1.0 for x in by_step['−30 %'])} of the {len(by_step['−30 %'])} −30 % "
                     "ones below it.")
        text += (" On this reading the misses measure how well the readings identify m (the +30 % paths end "
                 "soon after their step, with few readings at the new load), not the load-history integration: "
                 "the truth computes the same SPEC §7.1 growth without the engine's load-history code, and "
                 "tests/estimation/test_duty_filter.py checks the engine's against hand integration.")
        parts.append(text)
    over_cells = [c for c in misses["b"] if c["cov"] > hi]
    over = list(dict.fromkeys([c["method"] for c in over_cells]
                              + [c["method"] for c in misses["c"] if c["cov"] > hi]))
    if over:
        d_cov = [c["cov"] for c in over_cells] + [c["cov"] for c in misses["c"] if c["cov"] > hi]
        c_cov = [agg["constant", m, f]["cov"] for m in over for f in STAGES]
        f_cov = [summarise(res["future"][m]["control"])["cov"] for m in over]
        text = (f"Bounds (b) and (c) are missed by intervals too wide, for {', '.join(f'`{m}`' for m in over)}: "
                f"{_span(d_cov)} of the paths covered where the bound is missed; the constant-load control paths of "
                f"these methods are covered in {_span(c_cov)}, and the controls of the future change (the same "
                f"forecasts scored against the paths left at constant load) in {_span(f_cov)}.")
        if min(c_cov + f_cov) > hi:
            text += " The width is the filter's on this problem, with or without a load change."
        with_kernel = [m for m in over if ("joint kernel", m) in res["controls"]]
        joint = [summarise(_records(res, ("joint kernel", m), f))["cov"] for m in with_kernel for f in STAGES]
        if joint:
            text += (" With the joint Liu–West kernel the same constant-load control of "
                     f"{', '.join(f'`{m}`' for m in with_kernel)} is covered in {_span(joint)}")
            if np.mean(joint) < np.mean([agg["constant", m, f]["cov"] for m in with_kernel for f in STAGES]) - 0.03:
                text += (": the default marginal kernel (the default because it is the better calibrated one on "
                         "the Virkler panels, docs/estimation.md) breaks the log10 C–m correlation, which widens "
                         "the spread of the rate on this synthetic plate; the an_choi_kim rows of the "
                         "synthetic-accuracy section over-cover in the same way.")
            else:
                text += "."
        parts.append(text)
    under = [c for c in misses["b"] if c["cov"] < lo]
    for m in dict.fromkeys(c["method"] for c in under):
        mine = [c for c in under if c["method"] == m]
        where = ", ".join(f"{c['step']} at {int(100 * c['stage'])} % ({c['cov']:.3f})" for c in mine)
        text = (f"`{m}` is too narrow in {where}, where its constant-load control is covered in "
                + ", ".join(f"{agg['constant', m, c['stage']]['cov']:.3f}" for c in mine) + ".")
        if ("long life", m) in res["controls"]:
            long_cov = [summarise(_records(res, ("long life", m), c["stage"]))["cov"] for c in mine]
            const_cov = [agg["constant", m, c["stage"]]["cov"] for c in mine]
            decl_cov = [c["cov"] for c in mine]
            ratio = res["lives"]["−30 %"] / res["lives"]["constant"]
            noise = 1.96 * math.sqrt(0.09 / res["n_paths"])
            text += (f" The −30 % lives are {ratio:.1f}× as long as the control's; a control over a whole life at "
                     f"{CONTROL_LOW_LOAD:g}·Δσ, created at that load with no load history (median life "
                     f"{res['lives']['long life']:,.0f} cycles), is covered in "
                     + ", ".join(f"{x:.3f}" for x in long_cov) + " at the same stages.")
            if all(x <= d + noise for x, d in zip(long_cov, decl_cov, strict=True)) and max(long_cov) < lo:
                text += (" Likely reason: the miss comes with the long life (the intervals narrow as readings "
                         "accumulate), not with the step: without any load change the coverage is as low, within "
                         f"the ±{noise:.2f} a coverage of 0.9 has over {res['n_paths']} paths.")
            elif np.mean(long_cov) < np.mean(const_cov):
                text += (" Likely reason: part of the miss comes with the long life (the intervals narrow as "
                         "readings accumulate), the rest with the step.")
            else:
                text += " The long life alone does not explain it."
        long_explains = ("long life", m) in res["controls"] and max(
            summarise(_records(res, ("long life", m), c["stage"]))["cov"] for c in mine) < lo
        if not long_explains:
            pairs = []
            for c in mine:
                key = f"{c['step']} declared"
                w_d = float(np.median([r["width"] for r in _records(res, (key, m), c["stage"])]))
                w_c = float(np.median([r["width"] for r in _records(res, ("constant", m), c["stage"])]))
                e_d, e_c = agg[key, m, c["stage"]]["err"], agg["constant", m, c["stage"]]["err"]
                pairs.append((c, w_d / w_c, e_d / e_c))
            text += (" With the step declared, its median interval width (q95 − q05)/true RUL and its median error, "
                     "each as a ratio to the constant-load control's, are " + "; ".join(
                         f"{w:.2f} and {e:.2f} at {int(100 * c['stage'])} %" for c, w, e in pairs) + ".")
            if all(w < e < 1.0 for _, w, e in pairs):
                text += (" Likely reason for the step's part: the readings at two loads tell m apart from C, so "
                         "the forecast improves, but the interval narrows further than the error shrinks.")
                if m == "resample_move":
                    text += (" `resample_move`, the one method without a Liu–West kernel, is also the one that "
                             "under-covers in the synthetic section's load_shift scenario and on the Virkler panels.")
        parts.append(text)
    return "\n\n".join(parts)


# ---------------------------------------------------------------------------------- report
def _plot(res: dict, agg: dict) -> str:
    plt = pyplot()
    methods = res["methods"]
    fig, axes = plt.subplots(3, len(STAGES), figsize=(13, 9.5))
    x = np.arange(len(methods))
    width = 0.8 / len(CASES)
    for j, f in enumerate(STAGES):
        for c_i, c in enumerate(CASES):
            off = (c_i - (len(CASES) - 1) / 2) * width
            axes[0, j].bar(x + off, [agg[c, m, f]["err"] for m in methods], width, label=c)
            axes[1, j].bar(x + off, [agg[c, m, f]["cov"] for m in methods], width, label=c)
        axes[0, j].set(title=f"{int(100 * f)} % of the true life", ylabel="median |rel. RUL error|",
                       yscale="log")
        axes[1, j].set(ylabel="90 % interval coverage", ylim=(0, 1.05))
        axes[1, j].axhspan(*COVERAGE, color="0.85", zorder=0)
    for ax in axes[:2].flat:
        ax.set_xticks(x, methods, rotation=20, fontsize=8)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", ncol=len(CASES), fontsize=8, bbox_to_anchor=(0.5, 1.02))
    duties = ("default", "true duty")
    for d_i, d in enumerate(duties):
        off = (d_i - 0.5) * 0.4
        axes[2, 0].bar(x + off, [summarise(res["future"][m][d])["err"] for m in methods], 0.4, label=d)
        axes[2, 1].bar(x + off, [summarise(res["future"][m][d])["cov"] for m in methods], 0.4, label=d)
    axes[2, 0].set(title="+20 % after the forecast", ylabel="median |rel. RUL error|")
    axes[2, 1].set(title="+20 % after the forecast", ylabel="90 % interval coverage", ylim=(0, 1.05))
    axes[2, 1].axhspan(*COVERAGE, color="0.85", zorder=0)
    for ax in axes[2, :2]:
        ax.set_xticks(x, methods, rotation=20, fontsize=8)
    axes[2, 0].legend(fontsize=7, loc="upper center", bbox_to_anchor=(1.1, -0.22), ncol=2)
    p = res["paths"][0]
    ax = axes[2, 2]
    for name, path in p.items():
        ax.plot(path.cycles, 1e3 * path.truth, label=name)
    ax.axvline(p["+30 %"].step_at, color="k", ls=":", lw=1)
    ax.set(title="path 0: the control and its two steps", xlabel="cycles", ylabel="true crack (mm)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return savefig(fig, "duty_validation.png")


def render(res: dict) -> Section:
    agg = stage_summary(res)
    methods, n_paths = res["methods"], res["n_paths"]
    header = ["method", "case"] + [f"{int(100 * f)} % {c}" for f in STAGES for c in ("err", "cov90")]
    rows = [[f"`{m}`", c] + [x for f in STAGES for x in (f"{agg[c, m, f]['err']:.3f}", f"{agg[c, m, f]['cov']:.2f}")]
            for m in methods for c in CASES]
    b_rows, misses = bound_checks(res, agg)
    fut_rows = []
    for m in methods:
        c, d, t = (summarise(res["future"][m][k]) for k in ("control", "default", "true duty"))
        fut_rows.append([f"`{m}`", f"{d['err']:.3f}", f"{d['cov']:.2f}", f"{t['err']:.3f}", coverage_text(t),
                         "holds" if COVERAGE[0] <= t["cov"] <= COVERAGE[1] else "**missed**",
                         f"{c['err']:.3f}", coverage_text(c)])
    refused = res["refused"]
    ahead = "; ".join(f"{s}: " + ", ".join(f"{100 * res['ahead'][s, f]:.0f} % at {int(100 * f)} %" for f in STAGES)
                      for s in STEPS)
    lives = ", ".join(f"{name} {res['lives'][name]:,.0f}" for name in res["lives"])
    cov_sd = 1.96 * math.sqrt(0.9 * 0.1 / n_paths)
    intro = (
        f"{n_paths} paths of the An–Choi–Kim plate (seed {SEED}; σ_v = {SIGMA_V * 1e3:g} mm, a reading every "
        f"{READ_EVERY:.0f} cycles, increment noise σ_w = 0.05), each tracked by every method with the settings a "
        f"new component gets (N = {res['n']:,}, filter seed = path index). **constant**: the control path; "
        f"**±30 %**: the same random stream with the load stepped by ±30 % at 40–60 % of the control's life "
        f"(the truth by the engine's transition with u = m·ln ρ), **declared** with `set_loads` when the readings "
        f"reach the step (as the future duty while it is still ahead), **undeclared** not at all. Median true "
        f"lives (cycles): {lives}. The step was still ahead of the forecast in {ahead} of the declared forecasts. "
        f"err = median |median RUL − true| / true, cov90 = share of paths whose true RUL is in the 5–95 % "
        f"interval; with {n_paths} paths a coverage of 0.9 is known to about ±{cov_sd:.2f} (95 %). The protocol is "
        "in the module docstring of `bench/duty_validation.py`.")
    fut_intro = (
        f"**A load change after the forecast** ({n_paths} paths): readings up to a forecast point at 30–50 % "
        f"of the constant-load life, then +{100 * (FUTURE_RATIO - 1):.0f} % from "
        f"{min(res['delays']):,.0f}–{max(res['delays']):,.0f} cycles after it. The RUL at the forecast point "
        "with the default duty (the creation load until failure) and with the true future duty declared "
        "(`rul(duty=Duty((DutyBlock(n_before, load=Δσ), DutyBlock(None, load=1.2·Δσ)), ...))`). **control**: the "
        "default-duty forecast scored against the same path left at constant load (it shares every reading up to "
        "the forecast), i.e. the filter's own calibration at that point when the duty it assumes is right.")
    verdict = ["**Do the bounds hold?**"] + verdict_lines(misses, len(b_rows), len(methods))
    controls = [
        "**Controls for the misses.** The signed median error ln(median RUL / true RUL) and the mean posterior m "
        f"(true {TRUE_M}) at each stage:",
        table(["method", "stage", "ln err constant", "ln err +30 % declared", "ln err −30 % declared", "m̂ constant",
               "m̂ +30 % declared", "m̂ −30 % declared"], bias_rows(res)),
        "The constant-load control paths again with the joint Liu–West kernel (the methods that use one), and a "
        f"whole life at {CONTROL_LOW_LOAD:g}·Δσ for {', '.join(f'`{m}`' for m in LONG_LIFE_METHODS)} (the model "
        f"created at that load, so no load history; median life {res['lives']['long life']:,.0f} cycles against "
        f"the −30 % paths' {res['lives']['−30 %']:,.0f}), same seeds and settings otherwise:",
        table(["method", "control"] + [f"{int(100 * f)} % {c}" for f in STAGES for c in ("err", "cov90")],
              control_rows(res)) if res["controls"] else "(no control ran: no method of this run has one)",
    ]
    refusal = ("Readings the default guard refused (then applied with `force`): " + ", ".join(
        f"{k} {v[0]} of {v[1]:,}" for k, v in refused.items()) + ".")
    body = "\n\n".join([
        intro,
        table(header, rows),
        "**Bounds** (a) declared error / constant-load error (ratio of the medians, 90 % bootstrap interval "
        f"over paths) ≤ {ERROR_FACTOR}; (b) declared 90 % coverage in {COVERAGE[0]:.2f}–{COVERAGE[1]:.2f}:",
        table(["method", "step", "stage", "declared err", "constant err", "error ratio", "(a)", "declared cov90",
               "constant cov90", "(b)"], b_rows),
        fut_intro,
        table(["method", "default err", "default cov90", "true-duty err", "true-duty cov90", "(c)", "control err",
               "control cov90"], fut_rows),
        "\n".join(verdict),
        *controls,
        interpretation(res, agg, misses),
        refusal,
        _plot(res, agg),
    ])
    summary = [f"duty {m} {c}: err {' / '.join(fmt(agg[c, m, f]['err']) for f in STAGES)}, cov90 "
               f"{' / '.join(format(agg[c, m, f]['cov'], '.2f') for f in STAGES)}" for m in methods for c in CASES]
    summary += [f"duty future {m}: err default {r[1]} true duty {r[3]}, cov90 default {r[2]} true duty "
                f"{r[4]}, control cov90 {r[7]}" for m, r in zip(methods, fut_rows, strict=True)]
    m0 = DEFAULT_METHOD if DEFAULT_METHOD in methods else methods[0]
    headline = [f"Changing duty, `{m0}`: median RUL error at 50/75/90 % of life, +30 % step declared "
                + "/".join(f"{agg['+30 % declared', m0, f]['err']:.3f}" for f in STAGES) + " vs undeclared "
                + "/".join(f"{agg['+30 % undeclared', m0, f]['err']:.3f}" for f in STAGES) + " (constant load "
                + "/".join(f"{agg['constant', m0, f]['err']:.3f}" for f in STAGES) + "); "
                + f"bounds missed: (a) in {len(misses['a'])} of {len(misses['cells'])} cells, (b) in "
                + f"{len(misses['b'])} of {len(misses['cells'])}, (c) for {len(misses['c'])} of {len(methods)} "
                + "methods."]
    return Section("Changing duty", body, summary, headline=headline)


def run(quick: bool) -> Section:
    sec = render(measure(QUICK_PATHS, QUICK_METHODS)) if quick else render(measure(PATHS, METHODS))
    speed, lines = duty_speed.report(quick)
    sec.body += "\n\n" + speed
    sec.summary += lines
    return sec


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench.duty_validation", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"{QUICK_PATHS} paths, {', '.join(QUICK_METHODS)} only")
    args = ap.parse_args(argv)
    OUTPUT["dir"] = REPO / "bench" / "out" if args.quick else DOCS
    t0 = time.perf_counter()
    sec = run(args.quick)
    print(sec.body)
    print("\n".join(sec.summary))
    print(f"-- duty: {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
