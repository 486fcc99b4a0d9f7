"""Reconfiguration and renewal (SPEC §8): does a declared life event keep the RUL as good as it can be?

Protocol.  The An–Choi–Kim plate of ``bench/common.py`` (true m = 3.8, C = 1.5e-10, Δσ = 75 MPa,
a0 = 10 mm, failure at 50 mm, the bench's priors m ~ N(4.0, 0.2), ln C ~ N(−23, 1.1)), read every
:data:`READ_EVERY` cycles with white noise σ_v = :data:`SIGMA_V`; the truth is drawn with the engine's
own transition (increment noise σ_w = 0.05 included).  Every session is ``coupling_aware`` with the
settings a new component of the service gets (``new_component``: a disturbance memory of 10·ΔN_ref),
filter seed = path index, every reading through the default guard (a refused one is counted and
applied with ``force``, :func:`bench.common.guarded_update`).  Vectorised engine calls only, no HTTP.

1. **A system revision** (the synthetic section's coupling-shift scenario, with the revision that
   announces it).  The component is bound to the unit ``drive`` of a three-unit FRAM system
   (:data:`UNITS`).  In revision 1 the drive is loosely coupled (coupling loss :data:`LOSSES_BEFORE`);
   revision 2 adds a coupling from ``control`` into it (:data:`LOSSES_AFTER`), and the drive becomes the
   most coupled unit.  Its particle count and disturbance scale are the §2.4 allocation of each revision
   (``allocate_particles`` of :data:`BUDGET` particles, ``disturbance_scales`` of σ_u = :data:`SIGMA_U`).
   The truth: u = 0 before the revision at N_r = :data:`REVISION_AT` cycles, and from it on the new
   coupling raises the log growth rate by :data:`SHIFT` (×e^0.4 ≈ +49 %, two new σ_u; the same jump, time,
   σ_v and σ_u as the synthetic load_shift scenario), seed ``[SEED, 1, i]``.  Three sessions on the same
   readings: (a) **declared**, ``reconfigure(n, σ_u)`` of revision 2 before the first reading at or after
   N_r; (b) **no revision**, revision 1's settings throughout; (c) **fresh**, a new session with revision
   2's settings started at that reading from the plain prior (its crack prior N(that reading, σ_v), its
   clock started there) that sees only the readings after it.  RUL at :data:`REVISION_EVALS` cycles
   (3, 5 and 7 readings after N_r, the load_shift scenario's times).
2. **A repair.**  Path i (seed ``[SEED, 2, i]``) grows from a0 to failure; it is read up to the last
   reading at or before :data:`FIRST_LIFE_FRACTION` of its true life, N_0, and repaired there: a fresh
   crack drawn from :data:`RENEWAL_CRACK` grows with the same true constants, read from N_0 + 100 on.
   (a) **repair**: the first life's session, ``renew(N_0, "repair", crack)``, keeps its posterior of the
   constants; (b) **fresh**: a new session with the plain prior and the crack prior :data:`RENEWAL_CRACK`,
   its clock started at N_0; (c) **replace** (a control): the first life's session renewed with
   ``"replace"``, which draws the constants from the prior again and should score like (b).  RUL at the
   last reading at or before :data:`RENEWAL_STAGES` of the true second life.

Metrics: median |median RUL − true RUL| / true RUL, the share of paths whose true RUL lies in the 5–95 %
interval, the median width (q95 − q05)/true RUL and the mean CRPS (cycles, ``metrics.crps`` of the
quadrature RUL sample).  A comparison is the ratio of the median errors with a 90 % paired bootstrap
interval over paths (:data:`BOOTSTRAP` resamples): it **holds** when the ratio is ≤ 1, is **within seed
noise** when it is above 1 but its interval reaches 1, and is **missed** otherwise.  Nothing is tuned to
pass.  Run: ``python -m bench.reconfiguration [--quick]``.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.estimation import Estimator
from app.estimation.config import CrackPrior, ModelConfig
from app.estimation.metrics import crps
from app.estimation.paris import ParisModel
from app.estimation.rul.summary import summarise_rul
from app.fram.allocation import allocate_particles, disturbance_scales
from bench.common import (
    A0,
    A_CRIT,
    TRUE_LOG10_C,
    TRUE_M,
    Section,
    fmt,
    guarded_update,
    new_component,
    plate_model,
    table,
)

SEED = 8128
SIGMA_V = 0.0002
READ_EVERY = 100.0
METHOD = "coupling_aware"
BOOTSTRAP = 2000
QUANTILES = (0.05, 0.5, 0.95)
_LN10 = math.log(10.0)

# ---- 1. the system revision
UNITS = ("drive", "control", "supply")
MONITORED = "drive"
#: Coupling loss per unit in revision 1 and in revision 2 (which adds the coupling control → drive).
LOSSES_BEFORE = {"drive": 0.12, "control": 0.48, "supply": 0.30}
LOSSES_AFTER = {"drive": 0.60, "control": 0.55, "supply": 0.30}
SIGMA_U = 0.2
BUDGET, QUICK_BUDGET = 7000, 2000
REVISION_AT = 1500.0
SHIFT = 0.4
REVISION_EVALS = (1800.0, 2000.0, 2200.0)
REVISION_CASES = ("declared", "no revision", "fresh")
PATHS, QUICK_PATHS = 160, 12

# ---- 2. the repair
FIRST_LIFE_FRACTION = 0.9
RENEWAL_CRACK = {"mean": A0, "sd": 0.0002}
RENEWAL_STAGES = (0.25, 0.5)
RENEWAL_CASES = ("repair", "fresh", "replace")
RENEWAL_N, QUICK_RENEWAL_N = 2000, 500


# ------------------------------------------------------------------------------- the truth
@dataclass(frozen=True)
class TruePath:
    """Reading cycles, true and measured cracks, and the true failure cycles (crossing interpolated)."""

    cycles: np.ndarray
    truth: np.ndarray
    measured: np.ndarray
    eol: float


def _model() -> ParisModel:
    return ParisModel(ModelConfig.model_validate(plate_model(SIGMA_V)))


def grow(model: ParisModel, rng: np.random.Generator, a0: float, t0: float = 0.0, shift_at: float = math.inf,
         shift: float = 0.0) -> TruePath:
    """A true path from crack ``a0`` at ``t0`` cycles, read every READ_EVERY cycles until it fails; the log-rate
    rises by ``shift`` over every gap that starts at or after ``shift_at``. One transition draw and one
    measurement draw per gap."""
    a, t, cs, tr, ys = np.array([a0]), t0, [], [], []
    while True:
        u = shift if t >= shift_at else 0.0
        a_new, _ = model.transition(a, TRUE_LOG10_C, TRUE_M, u, READ_EVERY, rng)
        if a_new[0] >= A_CRIT:
            eol = t + READ_EVERY * (A_CRIT - a[0]) / (a_new[0] - a[0])
            return TruePath(np.array(cs), np.array(tr), np.array(ys), float(eol))
        a, t = a_new, t + READ_EVERY
        cs.append(t), tr.append(float(a[0])), ys.append(float(a[0] + SIGMA_V * rng.standard_normal()))


def revision_paths(n: int) -> list[TruePath]:
    model = _model()
    return [grow(model, np.random.default_rng([SEED, 1, i]), A0, shift_at=REVISION_AT, shift=SHIFT) for i in range(n)]


def renewal_paths(n: int) -> list[tuple[TruePath, float, TruePath]]:
    """Per path: (the first life, the repair cycles N_0, the second life from a fresh crack at N_0)."""
    model = _model()
    out = []
    for i in range(n):
        rng = np.random.default_rng([SEED, 2, i])
        first = grow(model, rng, A0)
        n0 = float(first.cycles[first.cycles <= FIRST_LIFE_FRACTION * first.eol][-1])
        a_new = float(model.draw_cracks(CrackPrior.model_validate(RENEWAL_CRACK), 1, rng)[0])
        out.append((first, n0, grow(model, rng, a_new, t0=n0)))
    return out


# --------------------------------------------------------------------------- the settings
def revision_settings(budget: int) -> dict[str, dict[str, float]]:
    """The drive's particle count and disturbance scale in each revision (SPEC §2.4)."""
    out = {}
    for name, losses in (("before", LOSSES_BEFORE), ("after", LOSSES_AFTER)):
        out[name] = {"n": allocate_particles(budget, UNITS, losses)[MONITORED],
                     "scale": disturbance_scales(SIGMA_U, UNITS, losses)[MONITORED],
                     "losses": losses}
    return out


def new_estimator(seed: int, n: int, scale: float | None, crack: dict | None = None) -> Estimator:
    """A new ``coupling_aware`` component's session, its crack prior ``crack`` (default the plate's a0)."""
    model = plate_model(SIGMA_V)
    if crack is not None:
        model["prior"]["crack_m"] = dict(crack)
    return Estimator.create(model, new_component(model, {"method": METHOD}), n_particles=n, disturbance_scale=scale,
                            seed=seed)


def rate_error(est: Estimator, true_crack: float, true_u: float) -> tuple[float, float]:
    """ln(growth rate the posterior gives at the true crack / true rate), weighted over the particles:
    (log10 C, m) and the disturbance u_i = û + δ_i of each particle against the true constants and u; and the
    part of it the disturbance carries, the weighted mean of u_i (the rest is the constants')."""
    c = est.cloud
    w = c.weights()
    log_dk = float(est.model.geometry.log_delta_k_clipped(np.array([true_crack]))[0])
    du = c.extras.get("du")
    u_i = est.method.disturbance()["u"] + (du if du is not None else np.zeros(c.n))
    constants = _LN10 * (c.log10_c - TRUE_LOG10_C) + (c.m - TRUE_M) * log_dk
    return float(np.dot(w, constants + u_i)) - true_u, float(np.dot(w, u_i))


def score(est: Estimator, true_rul: float, true_crack: float, true_u: float = 0.0) -> dict:
    """|relative error| of the median RUL, 5–95 % coverage, interval width / true RUL, CRPS, ln(median/true),
    the rate error at the true crack (:func:`rate_error`), the posterior mean of m and û."""
    dist = est.rul_distribution()
    q = summarise_rul(dist, est.as_of_cycles, QUANTILES)["rul_cycles"]["quantiles"]
    lo, med, hi = (math.inf if q[k] is None else q[k] for k in ("0.05", "0.5", "0.95"))
    finite = np.isfinite(dist.times)
    state = est.state()
    rate_err, u_total = rate_error(est, true_crack, true_u)
    return {"rel": abs(med - true_rul) / true_rul, "covered": bool(lo <= true_rul <= hi),
            "width": (hi - lo) / true_rul, "log_err": math.log(med / true_rul) if med > 0 else -math.inf,
            "crps": crps(dist.times[finite], dist.weights[finite], true_rul) if finite.any() else math.nan,
            "rate_err": rate_err, "u_total": u_total, "m": state["m"]["mean"],
            "u": state["disturbance"]["u"], "n": est.n_particles}


# ---------------------------------------------------------------------------- the tracking
def track_revision(path: TruePath, case: str, seed: int, settings: dict, tally: list[int]) -> dict[float, dict]:
    """Scores at REVISION_EVALS for one case of the revision scenario."""
    before, after = settings["before"], settings["after"]
    first = int(np.flatnonzero(path.cycles >= REVISION_AT)[0])
    last = int(np.flatnonzero(path.cycles <= max(REVISION_EVALS))[-1])
    out: dict[float, dict] = {}
    if case == "fresh":
        c0 = float(path.cycles[first])
        est = new_estimator(seed, after["n"], after["scale"], {"mean": float(path.measured[first]), "sd": SIGMA_V})
        for k in range(first + 1, last + 1):
            c = float(path.cycles[k])
            guarded_update(est, c - c0, float(path.measured[k]), tally)
            if c in REVISION_EVALS:
                out[c] = score(est, path.eol - c, float(path.truth[k]), SHIFT)
        return out
    est = new_estimator(seed, before["n"], before["scale"])
    m_before = math.nan
    for k in range(last + 1):
        c = float(path.cycles[k])
        if k == first:
            m_before = est.state()["m"]["mean"]
            if case == "declared":
                est.reconfigure(n_particles=after["n"], disturbance_scale=after["scale"])
        guarded_update(est, c, float(path.measured[k]), tally)
        if c in REVISION_EVALS:
            out[c] = score(est, path.eol - c, float(path.truth[k]), SHIFT) | {"m_before": m_before}
    return out


def _stage_indices(path: TruePath, start: float, life: float) -> dict[int, list[float]]:
    at: dict[int, list[float]] = {}
    for f in RENEWAL_STAGES:
        at.setdefault(int(np.flatnonzero(path.cycles <= start + f * life)[-1]), []).append(f)
    return at


def track_renewal(first: TruePath, n0: float, second: TruePath, case: str, seed: int, n: int,
                  tally: list[int]) -> dict[float, dict]:
    """Scores at RENEWAL_STAGES of the second life for one case of the repair scenario."""
    life = second.eol - n0
    at = _stage_indices(second, n0, life)
    if case == "fresh":
        est, offset = new_estimator(seed, n, None, RENEWAL_CRACK), n0
    else:
        est, offset = new_estimator(seed, n, None), 0.0
        for c, y in zip(first.cycles, first.measured, strict=True):
            if c > n0:
                break
            guarded_update(est, float(c), float(y), tally)
        est.renew(n0, case, RENEWAL_CRACK)  # type: ignore[arg-type]
    out: dict[float, dict] = {}
    for k in range(max(at) + 1):
        c = float(second.cycles[k])
        guarded_update(est, c - offset, float(second.measured[k]), tally)
        for f in at.get(k, ()):
            out[f] = score(est, second.eol - c, float(second.truth[k]))
    return out


def measure_revision(n_paths: int, budget: int) -> dict:
    settings = revision_settings(budget)
    paths = revision_paths(n_paths)
    tally = {case: [0, 0] for case in REVISION_CASES}
    records = {case: [track_revision(p, case, i, settings, tally[case]) for i, p in enumerate(paths)]
               for case in REVISION_CASES}
    return {"records": records, "settings": settings, "n_paths": n_paths, "budget": budget, "refused": tally,
            "lives": [p.eol for p in paths]}


def measure_renewal(n_paths: int, n: int) -> dict:
    paths = renewal_paths(n_paths)
    tally = {case: [0, 0] for case in RENEWAL_CASES}
    records = {case: [track_renewal(f, n0, s, case, i, n, tally[case]) for i, (f, n0, s) in enumerate(paths)]
               for case in RENEWAL_CASES}
    return {"records": records, "n_paths": n_paths, "n": n, "refused": tally,
            "first_lives": [f.eol for f, _, _ in paths], "repairs": [n0 for _, n0, _ in paths],
            "second_lives": [s.eol - n0 for _, n0, s in paths]}


# ------------------------------------------------------------------------------ statistics
def summarise(records: Sequence[dict]) -> dict:
    """Median |relative error|, coverage (and its counts), median width, mean CRPS, median ln error, mean û."""
    hits = int(sum(r["covered"] for r in records))
    return {"err": float(np.median([r["rel"] for r in records])), "cov": hits / len(records), "hits": hits,
            "n": len(records), "width": float(np.median([r["width"] for r in records])),
            "crps": float(np.nanmean([r["crps"] for r in records])),
            "log_err": float(np.median([r["log_err"] for r in records])),
            "rate_err": float(np.median([r["rate_err"] for r in records])),
            "u_total": float(np.median([r["u_total"] for r in records])),
            "m": float(np.mean([r["m"] for r in records])), "u": float(np.mean([r["u"] for r in records]))}


def paired_ratio(num: Sequence[float], den: Sequence[float], rng: np.random.Generator,
                 reps: int = BOOTSTRAP) -> tuple[float, float, float]:
    """median(num)/median(den) with a 90 % bootstrap interval, the paths resampled together (paired)."""
    x, y = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    idx = rng.integers(0, x.size, (reps, x.size))
    ratios = np.median(x[idx], axis=1) / np.median(y[idx], axis=1)
    lo, hi = np.quantile(ratios, [0.05, 0.95])
    return float(np.median(x) / np.median(y)), float(lo), float(hi)


def verdict(ratio: float, lo: float) -> str:
    """``holds`` (ratio ≤ 1), ``within seed noise`` (above 1, interval reaching 1) or ``missed``."""
    if ratio <= 1.0:
        return "holds"
    return "within seed noise" if lo <= 1.0 else "missed"


def compare(records: dict[str, list[dict]], base: str, others: Sequence[str], points: Sequence[float],
            seed: int) -> list[dict]:
    """Per point and other case: the error ratio base/other, its interval and the verdict."""
    rng = np.random.default_rng([SEED, seed])
    out = []
    for p in points:
        mine = [r[p]["rel"] for r in records[base]]
        for other in others:
            ratio, lo, hi = paired_ratio(mine, [r[p]["rel"] for r in records[other]], rng)
            out.append({"point": p, "other": other, "ratio": ratio, "lo": lo, "hi": hi,
                        "verdict": verdict(ratio, lo)})
    return out


def revision_summary(res: dict) -> dict:
    return {(case, p): summarise([r[p] for r in res["records"][case]]) for case in REVISION_CASES
            for p in REVISION_EVALS}


def renewal_summary(res: dict) -> dict:
    return {(case, f): summarise([r[f] for r in res["records"][case]]) for case in RENEWAL_CASES
            for f in RENEWAL_STAGES}


# ---------------------------------------------------------------------------------- report
def _cov(s: dict) -> str:
    return f"{s['cov']:.2f} ({s['hits']}/{s['n']})"


def _ratio(c: dict) -> str:
    return f"{c['ratio']:.2f} ({c['lo']:.2f}–{c['hi']:.2f})"


def interpretation(res: dict, agg: dict, comparisons: Sequence[dict]) -> str:
    """What the diagnostics say about each comparison of the declared revision that does not hold (generated
    from the run's numbers; empty when every one holds)."""
    bad = [c for c in comparisons if c["verdict"] != "holds"]
    if not bad:
        return ""
    trail = lambda case, key: " → ".join(f"{agg[case, p][key]:+.3f}" for p in REVISION_EVALS)  # noqa: E731
    lines = [f"At {c['point']:,.0f} cycles against {c['other']} ({c['verdict']}): the declared session's median rate "
             f"error at the true crack is {agg['declared', c['point']]['rate_err']:+.3f} against "
             f"{agg[c['other'], c['point']]['rate_err']:+.3f}, its median ln error "
             f"{agg['declared', c['point']]['log_err']:+.3f} against {agg[c['other'], c['point']]['log_err']:+.3f}."
             for c in bad]
    text = " ".join(lines) + (
        f" Rate error at {', '.join(f'{p:,.0f}' for p in REVISION_EVALS)} cycles: declared "
        f"{trail('declared', 'rate_err')}, no revision {trail('no revision', 'rate_err')}, fresh "
        f"{trail('fresh', 'rate_err')}; the part of the rate the disturbance carries (median of the weighted mean "
        f"û + δ_i; the jump is {SHIFT:g}): declared {trail('declared', 'u_total')}, no revision "
        f"{trail('no revision', 'u_total')}.")
    noise = [c for c in bad if c["verdict"] == "within seed noise"]
    if noise:
        text += (" Within seed noise (" + ", ".join(f"against {c['other']} at {c['point']:,.0f}" for c in noise)
                 + "): the ratio's 90 % interval reaches 1, so these paths do not tell the two apart there.")
    fresh_misses = [c for c in bad if c["other"] == "fresh" and c["verdict"] == "missed"]
    first = REVISION_EVALS[0]
    lag_then_overshoot = (agg["declared", first]["rate_err"] < 0
                          and all(agg["declared", c["point"]]["rate_err"] > 0 for c in fresh_misses))
    closer = all(abs(agg["fresh", c["point"]]["rate_err"]) < abs(agg["declared", c["point"]]["rate_err"])
                 for c in fresh_misses)
    if fresh_misses and lag_then_overshoot and closer:
        p = fresh_misses[0]["point"]
        m_before = float(np.mean([r[p]["m_before"] for r in res["records"]["declared"]]))
        share = agg["declared", p]["u_total"] / SHIFT
        text += (" Likely reason: a session that runs through the jump has to move its posterior from the rate "
                 "before it to the rate after it; it first lags (rate too low, RUL too long) and then overshoots "
                 f"(rate too high, RUL too short). At {p:,.0f} cycles the disturbance carries {100 * share:.0f} % of "
                 "the jump and the Paris constants the rest (resampling and the Liu–West kernel move them): the mean "
                 f"m̂ goes from {m_before:.2f} at N_r to {agg['declared', p]['m']:.2f}, which also steepens the growth "
                 "extrapolated to the longer cracks ahead. A fresh session sees only growth after the jump, an "
                 f"exact Paris law with C·e^{SHIFT:g}, so it has nothing to unlearn (its m̂ stays at "
                 f"{agg['fresh', p]['m']:.2f}, near the prior's 4.0, and C takes the jump); with σ_v = "
                 f"{SIGMA_V * 1e3:g} mm and a few hundred cycles of life left, the readings after the jump already "
                 "fix the rate it needs. The revision tells the session that the coupling changed, not by how much.")
        if agg["declared", p]["rate_err"] < agg["no revision", p]["rate_err"]:
            text += (" Against no revision the declared session's overshoot is smaller (the larger σ_u lets the "
                     "disturbance take part of the jump that would otherwise go into the constants).")
    return text


def render(rev: dict, ren: dict) -> Section:
    agg_r, agg_n = revision_summary(rev), renewal_summary(ren)
    cmp_r = compare(rev["records"], "declared", ("no revision", "fresh"), REVISION_EVALS, 1)
    cmp_n = compare(ren["records"], "repair", ("fresh", "replace"), RENEWAL_STAGES, 2)
    s_b, s_a = rev["settings"]["before"], rev["settings"]["after"]
    n_r, n_n = rev["n_paths"], ren["n_paths"]
    noise_r, noise_n = 1.96 * math.sqrt(0.09 / n_r), 1.96 * math.sqrt(0.09 / n_n)
    loss = lambda d: ", ".join(f"{u} {d[u]:g}" for u in UNITS)  # noqa: E731
    intro_r = (
        f"**A system revision** ({n_r} paths, seed {SEED}; σ_v = {SIGMA_V * 1e3:g} mm, a reading every "
        f"{READ_EVERY:.0f} cycles, `{METHOD}` with the settings a new component gets, filter seed = path index). "
        f"The component is bound to the unit `{MONITORED}` of a three-unit system. Revision 1 has coupling losses "
        f"{loss(LOSSES_BEFORE)}; revision 2 adds the coupling control → drive ({loss(LOSSES_AFTER)}). The §2.4 "
        f"allocation of {rev['budget']:,} particles and σ_u = {SIGMA_U:g} gives the drive N = {s_b['n']:,}, "
        f"σ_u = {s_b['scale']:.3g} in revision 1 and N = {s_a['n']:,}, σ_u = {s_a['scale']:.3g} in revision 2. "
        f"The truth: no disturbance before N_r = {REVISION_AT:,.0f} cycles, then the new coupling raises the "
        f"log growth rate by {SHIFT:g} (×{math.exp(SHIFT):.2f}, the synthetic load_shift scenario's jump); median "
        f"true life {np.median(rev['lives']):,.0f} cycles. **declared**: `reconfigure(N, σ_u)` of revision 2 "
        f"before the reading at N_r; **no revision**: revision 1's settings throughout; **fresh**: a new "
        f"session with revision 2's settings and the plain prior, its crack prior N(reading at N_r, σ_v), fed "
        f"only the readings after N_r. err = median |median RUL − true| / true; cov90 = share of paths whose "
        f"true RUL is in the 5–95 % interval (with {n_r} paths a coverage of 0.9 is known to about "
        f"±{noise_r:.2f}, 95 %); width = median (q95 − q05)/true RUL; CRPS = mean CRPS in cycles; ln err = "
        f"median ln(median RUL / true); rate err = median over paths of the posterior's mean ln(growth rate / true "
        f"rate) at the true crack (constants and disturbance together); m̂ = mean posterior m (true {TRUE_M:g}, prior "
        f"mean 4.0); û = mean EM disturbance estimate (the jump is {SHIFT:g}).")
    header = ["case", "RUL at (cycles)", "err", "cov90", "width", "CRPS", "ln err", "rate err", "m̂", "û", "N"]
    rows_r = []
    for case in REVISION_CASES:
        for p in REVISION_EVALS:
            s = agg_r[case, p]
            n_here = rev["records"][case][0][p]["n"]
            rows_r.append([f"**{case}**", f"{p:,.0f}", f"{s['err']:.3f}", _cov(s), f"{s['width']:.3f}",
                           f"{s['crps']:.1f}", f"{s['log_err']:+.3f}", f"{s['rate_err']:+.3f}", f"{s['m']:.3f}",
                           f"{s['u']:+.3f}", f"{n_here:,}"])
    cmp_rows_r = [[f"{c['point']:,.0f}", f"declared / {c['other']}", _ratio(c), c["verdict"]] for c in cmp_r]
    ok_r = all(c["verdict"] == "holds" for c in cmp_r)
    verdict_r = ("**Is the declared revision at least as accurate as both no revision and a fresh session?** "
                 + ("Yes, at all three points." if ok_r else "Not everywhere: " + "; ".join(
                     f"against {c['other']} at {c['point']:,.0f} cycles the error ratio is {_ratio(c)} "
                     f"({c['verdict']})" for c in cmp_r if c["verdict"] != "holds") + "."))
    intro_n = (
        f"**A repair** ({n_n} paths, seed {SEED}; same plate, σ_v and settings, N = {ren['n']:,}, default σ_u "
        f"of a component bound to no system). The first life is read up to the last reading at or before "
        f"{int(100 * FIRST_LIFE_FRACTION)} % of its true life (median repair at {np.median(ren['repairs']):,.0f} "
        f"cycles), then a fresh crack drawn from N({RENEWAL_CRACK['mean'] * 1e3:g} mm, "
        f"{RENEWAL_CRACK['sd'] * 1e3:g} mm) grows with the same true constants (median second life "
        f"{np.median(ren['second_lives']):,.0f} cycles). **repair**: the first life's session, `renew(N_0, "
        f"\"repair\", crack)`; **fresh**: a new session with the plain prior and that crack prior, started at N_0; "
        f"**replace** (control): the first life's session renewed with `\"replace\"` (constants from the prior "
        f"again, so it should score like fresh). RUL at the last reading at or before 25 % and 50 % of the "
        f"true second life; with {n_n} paths a coverage of 0.9 is known to about ±{noise_n:.2f}.")
    rows_n = []
    for case in RENEWAL_CASES:
        for f in RENEWAL_STAGES:
            s = agg_n[case, f]
            rows_n.append([f"**{case}**", f"{int(100 * f)} %", f"{s['err']:.3f}", _cov(s), f"{s['width']:.3f}",
                           f"{s['crps']:.1f}", f"{s['log_err']:+.3f}", f"{s['rate_err']:+.3f}", f"{s['m']:.3f}"])
    cmp_rows_n = [[f"{int(100 * c['point'])} %", f"repair / {c['other']}", _ratio(c), c["verdict"]] for c in cmp_n]
    beat = next(c for c in cmp_n if c["point"] == 0.25 and c["other"] == "fresh")
    w_rep, w_fr = agg_n["repair", 0.25]["width"], agg_n["fresh", 0.25]["width"]
    ctrl = compare(ren["records"], "replace", ("fresh",), (0.25,), 3)[0]
    verdict_n = ("**Does the repaired session beat a fresh prior at 25 % of the second life?** "
                 + ("Yes" if beat["ratio"] < 1.0 else "No") + f": error ratio repair / fresh {_ratio(beat)}, "
                 f"median interval width {w_rep:.3f} against {w_fr:.3f}, mean CRPS {agg_n['repair', 0.25]['crps']:.0f} "
                 f"against {agg_n['fresh', 0.25]['crps']:.0f} cycles. " + (
                     f"The replace control scores like the fresh session (error ratio replace / fresh at 25 %: "
                     f"{_ratio(ctrl)}, the interval holds 1), as it should: what the repair gains is the first "
                     "life's posterior of the constants." if ctrl["lo"] <= 1.0 <= ctrl["hi"] else
                     f"The replace control does not score like the fresh session here (error ratio replace / fresh "
                     f"at 25 %: {_ratio(ctrl)}, the interval misses 1), though both draw the constants from the prior "
                     "(the replaced one keeps the first life's disturbance state, and its own random stream)."))
    covs = [a[k]["cov"] for a in (agg_r, agg_n) for k in a]
    coverage_note = (f"Coverage is {min(covs):.2f}–{max(covs):.2f} in every row of both tables: the 5–95 % intervals "
                     "are wider than 90 % for every session (as in the synthetic section's load_shift rows), so the "
                     "coverage does not tell the cases apart; the error, the width and the CRPS do."
                     if min(covs) >= 0.95 else "")
    refusals = ("Readings the default guard refused (then applied with `force`): " + ", ".join(
        f"{k} {v[0]} of {v[1]:,}" for res in (rev, ren) for k, v in res["refused"].items()) + ".")
    body = "\n\n".join([
        intro_r, table(header, rows_r),
        "Error ratios (ratio of the median errors, 90 % paired bootstrap interval over paths; **holds**: ≤ 1, "
        "**within seed noise**: above 1 with the interval reaching 1, **missed**: otherwise):",
        table(["RUL at (cycles)", "comparison", "error ratio", "verdict"], cmp_rows_r), verdict_r,
        *([text] if (text := interpretation(rev, agg_r, cmp_r)) else []),
        intro_n, table(["case", "second life", "err", "cov90", "width", "CRPS", "ln err", "rate err", "m̂"], rows_n),
        table(["second life", "comparison", "error ratio", "verdict"], cmp_rows_n), verdict_n,
        *([coverage_note] if coverage_note else []), refusals])
    summary = [f"reconfig revision {case}: err {' / '.join(fmt(agg_r[case, p]['err']) for p in REVISION_EVALS)}, "
               f"cov90 {' / '.join(format(agg_r[case, p]['cov'], '.2f') for p in REVISION_EVALS)}"
               for case in REVISION_CASES]
    summary.append("reconfig revision declared at least as accurate as no revision and fresh: "
                   + ("yes" if ok_r else "no (" + ", ".join(f"{c['other']} at {c['point']:.0f}: {c['verdict']}"
                                                            for c in cmp_r if c["verdict"] != "holds") + ")"))
    summary += [f"reconfig renewal {case}: err {' / '.join(fmt(agg_n[case, f]['err']) for f in RENEWAL_STAGES)}, "
                f"cov90 {' / '.join(format(agg_n[case, f]['cov'], '.2f') for f in RENEWAL_STAGES)}, width "
                f"{' / '.join(fmt(agg_n[case, f]['width']) for f in RENEWAL_STAGES)}" for case in RENEWAL_CASES]
    summary.append(f"reconfig renewal repair beats fresh at 25 %: {'yes' if beat['ratio'] < 1.0 else 'no'} "
                   f"(error ratio {_ratio(beat)})")
    headline = [
        f"Reconfiguration, `{METHOD}`: median RUL error at {'/'.join(f'{p:,.0f}' for p in REVISION_EVALS)} cycles "
        "after a declared revision " + "/".join(f"{agg_r['declared', p]['err']:.3f}" for p in REVISION_EVALS)
        + ", without it " + "/".join(f"{agg_r['no revision', p]['err']:.3f}" for p in REVISION_EVALS)
        + ", a fresh session " + "/".join(f"{agg_r['fresh', p]['err']:.3f}" for p in REVISION_EVALS)
        + f"; after a repair, at 25 % of the second life {agg_n['repair', 0.25]['err']:.3f} against a fresh "
        f"prior's {agg_n['fresh', 0.25]['err']:.3f}."]
    return Section("Reconfiguration", body, summary, headline=headline)


def run(quick: bool) -> Section:
    if quick:
        return render(measure_revision(QUICK_PATHS, QUICK_BUDGET), measure_renewal(QUICK_PATHS, QUICK_RENEWAL_N))
    return render(measure_revision(PATHS, BUDGET), measure_renewal(PATHS, RENEWAL_N))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench.reconfiguration", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"{QUICK_PATHS} paths, fewer particles")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    sec = run(args.quick)
    print(sec.body)
    print("\n".join(sec.summary))
    print(f"-- reconfig: {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
