"""Fleet learning, leave-one-out (issue 15 §6): the fleet prior against independent priors.

Protocol.  Every held-out specimen is predicted twice with every method (``pf``, ``pf_mh``,
``pf_upi``, ``coupling_aware``, ``resample_move``), once per prior, with the same readings and
the same filter seed (one seed per specimen):

* **fleet** — a fleet fit (:func:`app.estimation.fleet.fit.fit_fleet` with the default
  :class:`FleetSettings`: the REML population prior of (log10 C, m) and the fleet's noise
  levels, as the engine fits them) on *all* readings of the *other* specimens; the held-out
  member then gets exactly what a component created ``from_fleet`` with that method copies
  (:func:`fleet_configs`: :func:`component_defaults` for that method, :func:`member_configs`,
  then the creation defaults of ``common.new_component``): the joint (log10 C, m) prior (for a
  method without a disturbance, the one the fit gives such a member), the model's σ_v, σ_w
  and ΔN_ref, and the estimator's disturbance scale and memory (the creation memory 10·ΔN_ref
  when the fit has none) and Liu–West kernel; crack prior N(first reading, the member's σ_v).
  One fit per held-out specimen, shared by all methods.
* **independent** — the baseline of ``bench/real_data.py``: leave-one-out secant-method fits
  (``datasets.loo_priors`` of ``datasets.paris_fit``) as independent normals on log10 C and m,
  σ_v = 0.1 mm (Virkler) or 0.005 in (Lu–Meeker), crack prior N(first reading, σ_v), and every
  other setting as a new component gets it (σ_w = 0.05, σ_u = 0.1, the default kernel, and for
  ``pf_upi`` and ``coupling_aware`` a disturbance memory of 10·ΔN_ref: ``common.new_component``).

Data.  Virkler (68 panels, mt panel, a_crit = 49.8 mm): the fleet and the secant fits use all
164 readings of the other 67 panels; the held-out panel is filtered from its first reading on
every 4th reading; its life is the cycles at 49.8 mm from all its readings.  Lu–Meeker
Alloy-A: the 12 of 21 paths that reach 1.6 in (the others are censored); every reading; both
priors are fitted on the other 11 of those 12 paths (the same pool for both priors).

Scoring.  At the last reading before 25, 50 and 75 % of the specimen's life: the quadrature RUL
distribution (default mode; for a method with a disturbance it carries the disturbance's
dynamics and spread), the truth = life − cycles of that reading, and per record the absolute
relative error of the median, whether the 90 % interval (quantiles 0.05/0.95) covers the
truth, the interval width / truth, the CRPS / truth and the α–λ verdict (α = 0.2, β = 0.5).
Tables: per stage the median relative error, the fraction covered, the median width and the
mean CRPS / truth over specimens.  Goals (issue 15) are checked on the Virkler fleet rows.

Over seeds.  A median over 68 (or 12) specimens moves by a few tenths of a point between filter
seeds, so the full run also re-runs the fleet prior with more filter seeds (specimen i gets
seed i + offset: :data:`VIRKLER_SEED_OFFSETS`, :data:`LU_MEEKER_SEED_OFFSETS`) on the same fits,
and judges "no method more than 10 % worse than ``pf``" on the seed means as well.

Fit time: every fit is timed (perf_counter); the total and the median single fit are
reported, and one fit on all 68 Virkler panels is timed against the issue's §7 bound (≤ 30 s on
one core).  The held-out fits skip the fit's own cross-fitted check (``cross_check=False``: its
scores are not used here).  ``--quick``: 8 held-out Virkler panels spread over the 68,
N = 1,000, ``pf`` and ``coupling_aware`` only.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from app.estimation import Estimator
from app.estimation.config import ModelConfig
from app.estimation.fleet.member import component_defaults, member_configs
from app.estimation.fleet.validation import interval_score
from app.estimation.metrics import alpha_lambda_accuracy, crps
from app.estimation.rul.distribution import RulDistribution
from app.estimation.rul.forecast import DisturbanceForecast, integrated_disturbance_sd
from app.estimation.rul.summary import summarise_rul
from bench import datasets
from bench.common import METHODS, Section, fmt, guarded_update, new_component, normals_probe, pyplot, savefig, table
from bench.real_data import LU_MEEKER_SIGMA_V, VIRKLER_SIGMA_V, VIRKLER_STRIDE

FRACTIONS = (0.25, 0.5, 0.75)
PRIORS = ("fleet", "independent")
QUICK_METHODS = ("pf", "coupling_aware")
QUICK_PANELS = 8
DEFAULT_FLEET_METHOD = "coupling_aware"
#: Issue 15 goals for a fleet member on Virkler, per life fraction.
GOAL_ERROR = {0.25: 0.07, 0.5: 0.04, 0.75: 0.06}
GOAL_COVERAGE = (0.85, 0.97)
GOAL_WIDTH = {0.25: 0.40, 0.5: 0.25, 0.75: 0.30}
#: Issue 37 (part 3): the default fleet method's widths late in life, with coverage in GOAL_COVERAGE.
SHARP_WIDTH = {0.25: 0.28, 0.5: 0.30, 0.75: 0.33}
#: z of the 95 % quantile: a 5–95 % interval of a log-normal of log-sd r spans e^{±Z90·r}
Z90 = 1.6448536269514722
#: A method may be at most this much worse (relative) than ``pf`` in median error.
PF_TOLERANCE = 0.10
#: Filter seed offsets of the seed-averaged check (added to each specimen's seed; 0 is the main run).
VIRKLER_SEED_OFFSETS = (0, 1000, 2000, 3000)
LU_MEEKER_SEED_OFFSETS = (0, 1000, 2000, 3000, 4000, 5000, 6000, 7000)
#: Issue §7: a 68-component fleet of ~160 readings fits in at most this many seconds.
FIT_BOUND_S = 30.0
_PLACEHOLDER_PRIOR = {"crack_m": {"mean": 0.01}, "log10_c": {"mean": -10.0}, "m": {"mean": 3.0}}


# ------------------------------------------------------------------ pure helpers (tested)
def stage_record(dist: RulDistribution, cycles_now: float, true_rul: float, fraction: float) -> dict:
    """The metrics of one prediction (a RUL distribution at ``cycles_now``) against the truth."""
    q = summarise_rul(dist, cycles_now, (0.05, 0.5, 0.95))["rul_cycles"]["quantiles"]
    lo, med, hi = q["0.05"], q["0.5"], q["0.95"]
    lo = 0.0 if lo is None else lo
    med = math.inf if med is None else med
    hi = math.inf if hi is None else hi
    finite = bool(np.all(np.isfinite(dist.times)))
    score = crps(dist.times, dist.weights, true_rul) if finite else math.inf
    return {"fraction": fraction, "true": true_rul, "median": med,
            "rel": abs(med - true_rul) / true_rul, "covered": bool(lo <= true_rul <= hi),
            "width": (hi - lo) / true_rul, "crps": score / true_rul,
            "score": interval_score(lo, hi, true_rul) / true_rul,
            "alpha": bool(alpha_lambda_accuracy(dist, true_rul, 0.2)["accurate"])}


def aggregate(records: Sequence[dict]) -> dict:
    """Per stage: median rel. error, coverage, median width, mean CRPS/true, count; α–λ over all."""
    out: dict = {}
    for f in FRACTIONS:
        rs = [r for r in records if r["fraction"] == f]
        if not rs:
            continue
        out[f] = {"err": float(np.median([r["rel"] for r in rs])),
                  "cov": float(np.mean([r["covered"] for r in rs])),
                  "width": float(np.median([r["width"] for r in rs])),
                  "crps": float(np.mean([r["crps"] for r in rs])),
                  "score": float(np.mean([r.get("score", math.nan) for r in rs])), "n": len(rs)}
    out["alpha"] = float(np.mean([r["alpha"] for r in records])) if records else math.nan
    return out


def goal_misses(agg: dict) -> list[str]:
    """The issue-15 goals an aggregated row misses, each with by how much ([] = all met)."""
    misses = []
    lo, hi = GOAL_COVERAGE
    for f in FRACTIONS:
        if f not in agg:
            misses.append(f"no predictions at {f:.0%}")
            continue
        s, tag = agg[f], f"{f:.0%}"
        if not s["err"] <= GOAL_ERROR[f]:
            misses.append(f"median error at {tag} {s['err']:.1%} > {GOAL_ERROR[f]:.0%} "
                          f"(by {100 * (s['err'] - GOAL_ERROR[f]):.1f} points)")
        if s["cov"] < lo:
            misses.append(f"coverage at {tag} {s['cov']:.2f} < {lo:.2f} (short by {lo - s['cov']:.2f})")
        elif s["cov"] > hi:
            misses.append(f"coverage at {tag} {s['cov']:.2f} > {hi:.2f} (over by {s['cov'] - hi:.2f})")
        if not s["width"] <= GOAL_WIDTH[f]:
            misses.append(f"median width at {tag} {s['width']:.2f} > {GOAL_WIDTH[f]:.2f} "
                          f"(by {s['width'] - GOAL_WIDTH[f]:.2f}, {s['width'] / GOAL_WIDTH[f] - 1:.0%} over)")
    return misses


def worse_than_pf(aggs: dict, tolerance: float = PF_TOLERANCE) -> list[str]:
    """Rows whose median error exceeds that of ``pf`` with the same prior by more than ``tolerance``
    (relative) at some stage; ``aggs`` maps (prior, method) to :func:`aggregate` output."""
    out = []
    for (prior, method), agg in aggs.items():
        ref = aggs.get((prior, "pf"))
        if method == "pf" or ref is None:
            continue
        for f in FRACTIONS:
            if f in agg and f in ref and agg[f]["err"] > (1 + tolerance) * ref[f]["err"]:
                out.append(f"{method} ({prior}) at {f:.0%}: {agg[f]['err']:.1%} against pf's "
                           f"{ref[f]['err']:.1%} ({agg[f]['err'] / ref[f]['err'] - 1:+.0%})")
    return out


def seed_average(aggs: Sequence[dict]) -> dict:
    """Per stage the mean over runs (filter seeds) of each :func:`aggregate` figure, and its spread.

    ``err_range`` is (min, max) of the runs' median errors; a stage missing from any run is left out.
    """
    out: dict = {}
    for f in FRACTIONS:
        runs = [a[f] for a in aggs if f in a]
        if not runs or len(runs) < len(aggs):
            continue
        out[f] = {k: float(np.mean([r.get(k, math.nan) for r in runs]))
                  for k in ("err", "cov", "width", "crps", "score")}
        out[f]["err_range"] = (min(r["err"] for r in runs), max(r["err"] for r in runs))
        out[f]["n"] = runs[0]["n"]
    return out


def seeds_paragraph(name: str, averaged: dict, offsets: Sequence[int]) -> str:
    """The seed-averaged fleet rows of one data set and its verdict against ``pf``."""
    head = (f"**Over filter seeds, {name}** (fleet prior; the same fits, {len(offsets)} filter seeds: the "
            f"table's and moved by {', '.join(f'{o:,}' for o in offsets[1:])}; the mean over seeds of each "
            "figure, and the range of the median error):")
    header = ["method"] + [f"{x} {f:.0%}" for f in FRACTIONS for x in ("err", "range", "cov90", "width", "CRPS", "IS")]
    body = []
    for (_, m), a in averaged.items():
        row: list = [m]
        for f in FRACTIONS:
            s = a.get(f)
            row += ([f"{s['err']:.1%}", f"{s['err_range'][0]:.1%}–{s['err_range'][1]:.1%}", f"{s['cov']:.2f}",
                     s["width"], s["crps"], s["score"]] if s else ["–"] * 6)
        body.append(row)
    worse = worse_than_pf(averaged)
    verdict = ("* Against `pf` over seeds (mean median error > 10 % relative worse at any stage): "
               + ("no method is." if not worse else "; ".join(worse) + "."))
    return "\n\n".join([head, table(header, body), verdict])


def goals_paragraph(aggs: dict, prior: str = "fleet") -> str:
    """The Goals paragraph, from the numbers: the default fleet method first, then the others."""
    methods = [m for (p, m) in aggs if p == prior]
    order = [m for m in (DEFAULT_FLEET_METHOD,) if m in methods] + [m for m in methods if m != DEFAULT_FLEET_METHOD]
    lines = []
    for m in order:
        misses = goal_misses(aggs[prior, m])
        who = f"`{m}`" + (" (the default method of a fleet asset)" if m == DEFAULT_FLEET_METHOD else "")
        lines.append(f"* {who}: " + ("**meets every goal**." if not misses else
                                     f"misses {len(misses)}: " + "; ".join(misses) + "."))
    worse = worse_than_pf(aggs)
    lines.append("* Against `pf` with the same prior (median error > 10 % relative worse at any stage): "
                 + ("no method is." if not worse else "; ".join(worse) + "."))
    return "\n".join(lines)


def sharpness_lines(agg: dict) -> list[str]:
    """Issue 37's late-life check of one aggregated row: median width within :data:`SHARP_WIDTH` and
    coverage inside :data:`GOAL_COVERAGE` at each stage, the interval score shown beside them."""
    lo, hi = GOAL_COVERAGE
    out = []
    for f in FRACTIONS:
        if f not in agg:
            continue
        s = agg[f]
        ok_w, ok_c = s["width"] <= SHARP_WIDTH[f], lo <= s["cov"] <= hi
        out.append(f"{'goal met' if ok_w and ok_c else 'MISS'}: {f:.0%} of life, width {s['width']:.3f} "
                   f"(at most {SHARP_WIDTH[f]:.2f}), coverage {s['cov']:.2f} (in [{lo}, {hi}]), interval score "
                   f"{s.get('score', math.nan):.3f}")
    return out


def disturbance_width(true_rul: float, scale: float, memory_cycles: float | None) -> float:
    """The 5–95 % width / true RUL the disturbance's future fluctuation alone gives a remaining life of
    ``true_rul`` cycles (the quadrature's log-normal spread, :func:`~app.estimation.rul.forecast.spread_by_disturbance`,
    with the OU started at its current value); 0 without a disturbance."""
    if scale <= 0.0 or memory_cycles is None:
        return 0.0
    fc = DisturbanceForecast(memory_cycles=memory_cycles, stationary_sd=scale)
    # an OU alone: no random walk, so the reference gap (the last argument) does not enter
    r = float(integrated_disturbance_sd(np.array([true_rul]), fc, 1000.0)[0]) / true_rul
    return math.exp(0.5 * r * r) * (math.exp(Z90 * r) - math.exp(-Z90 * r))


def disturbance_share(specs: Sequence[datasets.Specimen], base: dict, stride: int, held_out: Sequence[int],
                      fits: dict[int, dict]) -> dict[float, float]:
    """Per stage, the median over the held-out specimens of :func:`disturbance_width` with each one's fit
    (its τ and memory) at its true remaining life from the last reading before the stage."""
    out: dict[float, list[float]] = {f: [] for f in FRACTIONS}
    for i in held_out:
        s, noise = specs[i], fits[i]["noise"]
        life = datasets.crossing_cycles(s, base["critical_crack_m"])
        cyc = s.cycles[::stride]
        for f in FRACTIONS:
            now = float(cyc[cyc <= f * life].max())
            out[f].append(disturbance_width(life - now, float(noise.get("disturbance_scale") or 0.0),
                                            noise.get("disturbance_memory_cycles")))
    return {f: float(np.median(v)) for f, v in out.items()}


def goal_count(aggs: dict, prior: str = "fleet") -> dict[str, int]:
    """Number of missed goals per method (for the summary line)."""
    return {m: len(goal_misses(a)) for (p, m), a in aggs.items() if p == prior}


# ------------------------------------------------------------------ fitting and tracking
def _history_model(base: dict) -> ModelConfig:
    """The ModelConfig a fleet member's history needs (the prior and σ_v are placeholders)."""
    return ModelConfig.model_validate(dict(base, measurement_noise_m=1e-4, prior=_PLACEHOLDER_PRIOR))


def loo_fleet_fits(specs: Sequence[datasets.Specimen], base: dict, held_out: Sequence[int],
                   settings) -> tuple[dict[int, dict], list[float]]:
    """For each held-out index: the fit (its JSON answer, slimmed) of a fleet of all other specimens.

    Returns (fits by index, the fit times in seconds); one fit per held-out specimen, shared
    by every method (``component_defaults`` turns it into what a member copies)."""
    from app.estimation.fleet.component import ComponentHistory
    from app.estimation.fleet.fit import fit_fleet

    model = _history_model(base)
    histories = [ComponentHistory(s.name, model, s.cycles, s.crack_m) for s in specs]
    fits, times = {}, []
    for i in held_out:
        t0 = time.perf_counter()
        fit = fit_fleet(histories[:i] + histories[i + 1:], settings)
        times.append(time.perf_counter() - t0)
        d = fit.to_dict()
        fits[i] = {k: d[k] for k in ("mean", "cov", "noise", "excluded", "correlation", "n_components",
                                  "rate_correction")}
    return fits, times


def time_full_fit(specs: Sequence[datasets.Specimen], base: dict) -> tuple[float, int, int]:
    """Seconds of one default fit on all the specimens; with the components and readings used."""
    from app.estimation.fleet.component import ComponentHistory
    from app.estimation.fleet.fit import fit_fleet
    from app.estimation.fleet.settings import FleetSettings

    model = _history_model(base)
    histories = [ComponentHistory(s.name, model, s.cycles, s.crack_m) for s in specs]
    t0 = time.perf_counter()
    fit = fit_fleet(histories, FleetSettings())
    return time.perf_counter() - t0, len(fit.components), fit.n_measurements


def fleet_configs(base: dict, first: float, fit: dict, method: str) -> tuple[dict, dict]:
    """(model, estimator) of a member created ``from_fleet`` with ``method``, built as the service builds it:
    the fit's copies (:func:`member_configs`, a null copied value counting as not given) and then the
    creation defaults a new component gets (a disturbance memory when the fit has none)."""
    model, est = member_configs(base, first, component_defaults(fit, method), method)
    return model, new_component(model, {k: v for k, v in est.items() if v is not None})


def independent_configs(base: dict, first: float, prior: dict, sigma_v: float, method: str) -> tuple[dict, dict]:
    """(model, estimator) of the baseline: independent LOO priors and the settings a new component gets."""
    model = dict(base, measurement_noise_m=sigma_v, prior={"crack_m": {"mean": first, "sd": sigma_v}, **prior})
    return model, new_component(model, {"method": method})


def track(cycles: np.ndarray, values: np.ndarray, life: float, model: dict, estimator: dict, n: int,
          seed: int, tally: list[int] | None = None) -> list[dict]:
    """Stream the readings; a :func:`stage_record` at the last reading before each life fraction.

    Readings go through the default guard (:func:`guarded_update`), its refusals counted in ``tally``.
    """
    est = Estimator.create(model, estimator, n_particles=n, seed=seed)
    tally = [0, 0] if tally is None else tally
    out, k = [], 0
    for f in FRACTIONS:
        while k < len(cycles) and cycles[k] <= f * life:
            guarded_update(est, float(cycles[k]), float(values[k]), tally)
            k += 1
        out.append(stage_record(est.rul_distribution(), est.cycles, life - est.cycles, f))
    return out


def evaluate(specs: Sequence[datasets.Specimen], base: dict, sigma_v: float, stride: int,
             held_out: Sequence[int], fits: dict[int, dict], methods: Sequence[str], n: int,
             priors: Sequence[str] = PRIORS, seed_offset: int = 0) -> tuple[dict, dict]:
    """({(prior, method): records over the held-out specimens}, refusals); fits use all readings of
    the others.  Specimen i is filtered with seed i + ``seed_offset``."""
    a_crit = base["critical_crack_m"]
    indep = datasets.loo_priors([datasets.paris_fit(s, base) for s in specs])
    res: dict = {(p, m): [] for p in priors for m in methods}
    refusals = {(p, m): [0, 0] for p in priors for m in methods}
    for i in held_out:
        s = specs[i]
        life = datasets.crossing_cycles(s, a_crit)
        cyc, val = s.cycles[::stride], s.crack_m[::stride]
        first = float(s.crack_m[0])
        for m in methods:
            for p in priors:
                model, est = (fleet_configs(base, first, fits[i], m) if p == "fleet"
                              else independent_configs(base, first, indep[i], sigma_v, m))
                recs = track(cyc, val, life, model, est, n, seed=i + seed_offset, tally=refusals[p, m])
                res[p, m] += [r | {"specimen": s.name} for r in recs]
    return res, refusals


def fleet_over_seeds(main: dict, specs: Sequence[datasets.Specimen], base: dict, sigma_v: float, stride: int,
                     held_out: Sequence[int], fits: dict[int, dict], methods: Sequence[str], n: int,
                     offsets: Sequence[int]) -> dict:
    """{("fleet", method): :func:`seed_average`} over the main run (``main``, offset 0) and the
    fleet prior re-run with every other filter seed offset."""
    runs = {m: [main["fleet", m]] for m in methods}
    for off in offsets[1:]:
        res, _ = evaluate(specs, base, sigma_v, stride, held_out, fits, methods, n, ("fleet",), off)
        for (_, m), recs in res.items():
            runs[m].append(aggregate(recs))
    return {("fleet", m): seed_average(a) for m, a in runs.items()}


# ------------------------------------------------------------------ report
def refusals_line(counts: dict[str, dict]) -> str:
    """``dataset prior/method refused/readings`` for every run, on one line."""
    return "; ".join(f"{ds} {p}/{m} {r}/{t}" for ds, c in counts.items() for (p, m), (r, t) in c.items())


def refusals_paragraph(counts: dict[str, dict]) -> str:
    """How many genuine readings the default guard (``outliers: reject``, 8 predictive sds) refused."""
    total = sum(r for c in counts.values() for r, _ in c.values())
    readings = sum(t for c in counts.values() for _, t in c.values())
    head = (f"**Bad-reading guard on genuine data** (docs/estimation.md \"Bad readings\"): every reading above "
            f"went through the default guard (`outliers: reject`, 8 predictive sds) before it was applied; "
            f"it refused **{total}** of {readings:,} readings")
    if total == 0:
        return head + " (every method, both priors, both data sets)."
    worst = [f"{ds} {p}/{m}: {r} of {t}" for ds, c in counts.items() for (p, m), (r, t) in c.items() if r]
    return head + " (a refused reading was counted and then applied with `force`): " + "; ".join(worst) + "."



HEADER = ["prior", "method"] + [h for f in FRACTIONS for h in
                                (f"{f:.0%} err", f"{f:.0%} cov90", f"{f:.0%} width", f"{f:.0%} CRPS",
                                 f"{f:.0%} IS")] + ["α–λ"]


def rows(aggs: dict) -> list[list]:
    out = []
    for (p, m), a in aggs.items():
        row: list = [p, m]
        for f in FRACTIONS:
            s = a[f]
            row += [f"{s['err']:.1%}", f"{s['cov']:.2f}", s["width"], s["crps"], s.get("score", math.nan)]
        out.append(row + [a["alpha"]])
    return out


def _plot(aggs: dict, name: str, title: str, goals: bool) -> str:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    methods = list(dict.fromkeys(m for _, m in aggs))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    x = np.array(FRACTIONS)
    for j, m in enumerate(methods):
        for p, ls, mk in (("fleet", "-", "o"), ("independent", "--", "s")):
            a = aggs.get((p, m))
            if a is None:
                continue
            kw = {"color": colours[j % len(colours)], "ls": ls, "marker": mk, "label": f"{m} ({p})"}
            axes[0].plot(x, [a[f]["err"] * 100 for f in FRACTIONS], **kw)
            axes[1].plot(x, [a[f]["cov"] for f in FRACTIONS], **kw)
    if goals:
        axes[0].plot(x, [GOAL_ERROR[f] * 100 for f in FRACTIONS], "k:", marker="_", ms=14, label="goal (median error)")
        axes[1].axhspan(*GOAL_COVERAGE, color="0.85", zorder=0, label="goal band (coverage)")
    axes[1].axhline(0.9, color="k", ls="--", lw=1)
    axes[0].set(ylabel="median |relative RUL error| (%)", title=f"{title}: median error", ylim=(0, None))
    axes[1].set(ylabel="90 % interval coverage", title=f"{title}: coverage", ylim=(0, 1.05))
    for ax in axes:
        ax.set_xticks(x, [f"{f:.0%} of life" for f in FRACTIONS])
    handles, labels = axes[0].get_legend_handles_labels()
    h1, l1 = axes[1].get_legend_handles_labels()
    handles += [h for h, lab in zip(h1, l1, strict=True) if lab == "goal band (coverage)"]
    labels += [lab for lab in l1 if lab == "goal band (coverage)"]
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=4, fontsize=7, frameon=False)
    return savefig(fig, name)


def _spread(values: Sequence[float | None], scale: float = 1.0, digits: int = 3) -> str:
    """'median x (range lo–hi)' of the finite values; 'none' counted apart."""
    vals = np.array([v * scale for v in values if v is not None and math.isfinite(v)])
    none = len(values) - vals.size
    if vals.size == 0:
        return "none"
    if np.ptp(vals) <= 1e-12 * max(abs(vals).max(), 1e-300):
        text = f"{vals[0]:.{digits}g}"
    else:
        text = f"median {np.median(vals):.{digits}g} (range {vals.min():.{digits}g} to {vals.max():.{digits}g})"
    return text + (f", none in {none}" if none else "")


def _noise_line(fits: dict[int, dict]) -> str:
    """The fitted noise levels over the leave-one-out fits, as the fits report them."""
    noise = [f["noise"] for f in fits.values()]
    parts = [f"σ_v {_spread([z['measurement_noise_m'] for z in noise], 1e3)} mm",
             f"σ_w {_spread([z['process_noise'] for z in noise])}",
             f"disturbance sd τ {_spread([z.get('disturbance_scale') for z in noise])}",
             f"memory {_spread([z.get('disturbance_memory_cycles') for z in noise])} cycles"]
    tried = [z["disturbance"] for z in noise if isinstance(z.get("disturbance"), dict)]
    if tried:
        kept = sum(bool(t["supported"]) for t in tried)
        parts.append(f"the disturbance kept by the AIC in {kept} of {len(tried)} fits (log-likelihood gain "
                     f"{_spread([t['log_likelihood_gain'] for t in tried])} for its "
                     f"{tried[0]['parameters']} parameters; fitted τ "
                     f"{_spread([t['fitted_scale'] for t in tried])}, memory "
                     f"{_spread([t['fitted_memory_cycles'] for t in tried])} cycles)")
    wo = [z["without_disturbance"] for z in noise if isinstance(z.get("without_disturbance"), dict)]
    if wo:
        parts.append(f"without a disturbance (the levels of pf, pf_mh, resample_move) σ_v "
                     f"{_spread([z['measurement_noise_m'] for z in wo], 1e3)} mm, "
                     f"σ_w {_spread([z['process_noise'] for z in wo])}")
    rho = [f["correlation"] for f in fits.values()]
    parts.append(f"population correlation ρ(log10 C, m) {_spread(rho)}")
    excl = sorted({e["key"] for f in fits.values() for e in f["excluded"]})
    parts.append(f"members excluded by the fits: {', '.join(excl) if excl else 'none'}")
    return "; ".join(parts)


def run(quick: bool) -> Section:
    try:
        vk, lm = datasets.virkler(), datasets.lu_meeker()
    except FileNotFoundError as exc:
        return Section("Fleet learning (leave-one-out)", f"**Real data absent**: {exc}. Nothing was run.",
                       [f"fleet: ABSENT ({exc})"])
    from app.estimation.fleet.settings import FleetSettings

    n = 1000 if quick else 5000
    methods = QUICK_METHODS if quick else METHODS
    # the held-out fits skip the fit's own cross-fitted check (its scores are not used here); the
    # timed fit on all panels runs with the default settings, check included
    settings = FleetSettings(cross_check=False)
    probe = normals_probe()
    vk_base, lm_base = datasets.VIRKLER_MODEL, datasets.LU_MEEKER_MODEL
    vk_held = (sorted({int(round(v)) for v in np.linspace(0, len(vk) - 1, QUICK_PANELS)}) if quick
               else list(range(len(vk))))
    lm_specs = [s for s in lm if datasets.crossing_cycles(s, lm_base["critical_crack_m"]) is not None]
    lm_held = list(range(len(lm_specs)))

    full_s, full_k, full_n = time_full_fit(vk, vk_base)
    print(f"   one default fit on all {full_k} Virkler panels ({full_n} readings): {full_s:.1f} s", flush=True)
    vk_fits, vk_times = loo_fleet_fits(vk, vk_base, vk_held, settings)
    print(f"   {len(vk_times)} Virkler leave-one-out fits: {sum(vk_times):.0f} s", flush=True)
    lm_fits, lm_times = loo_fleet_fits(lm_specs, lm_base, lm_held, settings)
    t0 = time.perf_counter()
    res_v, refused_v = evaluate(vk, vk_base, VIRKLER_SIGMA_V, VIRKLER_STRIDE, vk_held, vk_fits, methods, n)
    t_vk = time.perf_counter() - t0
    t0 = time.perf_counter()
    res_l, refused_l = evaluate(lm_specs, lm_base, LU_MEEKER_SIGMA_V, 1, lm_held, lm_fits, methods, n)
    t_lm = time.perf_counter() - t0
    agg_v = {k: aggregate(v) for k, v in res_v.items()}
    agg_l = {k: aggregate(v) for k, v in res_l.items()}
    t0 = time.perf_counter()
    seeds_v = seeds_l = None
    if not quick:
        seeds_v = fleet_over_seeds(agg_v, vk, vk_base, VIRKLER_SIGMA_V, VIRKLER_STRIDE, vk_held, vk_fits,
                                   methods, n, VIRKLER_SEED_OFFSETS)
        seeds_l = fleet_over_seeds(agg_l, lm_specs, lm_base, LU_MEEKER_SIGMA_V, 1, lm_held, lm_fits,
                                   methods, n, LU_MEEKER_SEED_OFFSETS)
    t_seeds = time.perf_counter() - t0

    fit_ok = "within" if full_s <= FIT_BOUND_S else "**over**"
    timing = (f"**Fit time** (one process on a 2-core shared machine; 20,000 normals take {probe:.0f} µs now): "
              f"one default fit on all {full_k} Virkler panels ({full_n:,} readings) took **{full_s:.1f} s**, "
              f"{fit_ok} the issue's §7 bound of {FIT_BOUND_S:.0f} s. Leave-one-out fits (without the "
              f"fit's own cross-fitted check): Virkler {len(vk_times)} fits, "
              f"total {sum(vk_times):.0f} s, median {np.median(vk_times):.1f} s (max {max(vk_times):.1f} s); "
              f"Lu–Meeker {len(lm_times)} fits, total {sum(lm_times):.0f} s, median {np.median(lm_times):.2f} s. "
              f"Filtering and RUL for all methods and both priors: Virkler {t_vk:.0f} s, Lu–Meeker {t_lm:.0f} s"
              + (f"; the seed-averaged checks {t_seeds:.0f} s." if not quick else "."))
    goals = goals_paragraph(agg_v)
    sharp_src = seeds_v.get(("fleet", DEFAULT_FLEET_METHOD)) if seeds_v else agg_v.get(("fleet", DEFAULT_FLEET_METHOD))
    sharp = sharpness_lines(sharp_src) if sharp_src else []
    share = disturbance_share(vk, vk_base, VIRKLER_STRIDE, vk_held, vk_fits)
    sharp_text = (
        f"**Sharp late in life** (issue 37: `{DEFAULT_FLEET_METHOD}` with the fleet prior, median width at most "
        + " / ".join(f"{SHARP_WIDTH[f]:.2f}" for f in FRACTIONS) + " with coverage in "
        f"[{GOAL_COVERAGE[0]}, {GOAL_COVERAGE[1]}], the interval score (Gneiting–Raftery, 90 %, relative to the "
        f"true RUL; lower is better) beside them; {'the mean over the filter seeds above' if seeds_v else 'one seed'}):"
        "\n\n" + "\n".join(f"* {x}" for x in sharp) + "\n\nWhy the width grows: the width the disturbance's future "
        "fluctuation alone gives (each fit's τ and memory, the quadrature's log-normal spread at the true remaining "
        "life; median over the panels) is " + " / ".join(f"{share[f]:.3f}" for f in FRACTIONS)
        + " at 25 / 50 / 75 % of life. The remaining life shrinks towards a few of the disturbance's memories, "
        "over which its fluctuation no longer averages out, so its share of the relative width grows (docs/fleets.md, "
        "\"Why the intervals widen late in life\").")
    lm_goals = goals_paragraph(agg_l)
    body = "\n\n".join([
        "Leave-one-out validation of fleet learning (SPEC §6): each specimen is held out, a fleet is fitted "
        "on the others (`app.estimation.fleet.fit.fit_fleet`, default settings) and the held-out specimen is "
        "tracked as a new member created `from_fleet` with that method would be (`fleet_configs`): the "
        "fit's joint (log10 C, m) prior, σ_v and σ_w (for `pf`, `pf_mh` and `resample_move` the prior and "
        "levels the fit gives a method without a disturbance, where it gives them), the mean-reverting disturbance "
        "(scale, memory) when the fit keeps it (the AIC against the same model without it; a fit that drops "
        "it gives every method τ = 0 and the levels without a disturbance, and `pf_upi` and `coupling_aware` "
        "the creation memory 10·ΔN_ref, which with τ = 0 changes nothing) and the joint kernel; crack prior "
        "at the first reading with sd = that σ_v. The "
        "baseline (**independent**) is the Real data section's setup: leave-one-out secant fits as "
        "independent normal priors, σ_v = 0.1 mm (Virkler) / 0.005 in "
        "(Lu–Meeker) and what a new component gets by default: σ_w = 0.05, σ_u = 0.1, the default kernel and, "
        "for `pf_upi` and `coupling_aware`, a disturbance memory of 10·ΔN_ref = 10,000 cycles. Same readings "
        "and filter seed for "
        "both priors and every method; quadrature RUL; predictions at the last reading before 25/50/75 % "
        "of life. Columns: **err** = median |RUL median − true| / true, **cov90** = fraction of specimens "
        "whose 5–95 % interval covers the true RUL, **width** = median (q95 − q05) / true, **CRPS** = mean "
        "CRPS / true, **α–λ** = fraction of all predictions with ≥ 50 % mass within ±20 % of the truth.",
        timing,
        f"**Virkler, Hillberry & Goel (1979)**: {len(vk_held)} of 68 panels held out"
        f"{' (quick run)' if quick else ''}, each filtered on every {VIRKLER_STRIDE}th reading, N = {n:,}; "
        f"fleets fitted on all 164 readings of the other 67 panels.",
        table(HEADER, rows(agg_v)), _plot(agg_v, "fleet_virkler.png", "Virkler", goals=True),
        f"Fitted noise levels over the {len(vk_fits)} Virkler fits: {_noise_line(vk_fits)}.",
        *([seeds_paragraph("Virkler", seeds_v, VIRKLER_SEED_OFFSETS)] if seeds_v else []),
        "**Goals** (issue 15, Virkler, fleet prior; median error ≤ 7 / 4 / 6 %, 90 % coverage in "
        "[0.85, 0.97], median width ≤ 0.40 / 0.25 / 0.30 at 25 / 50 / 75 % of life)"
        + (" — quick run on 8 panels: indicative only" if quick else "") + ":\n\n" + goals,
        sharp_text,
        f"**Lu & Meeker (1993) Alloy-A**: the {len(lm_specs)} of 21 paths that reach 1.6 in, each held out in "
        f"turn; every reading; both priors fitted on the other {len(lm_specs) - 1} of those paths; N = {n:,}.",
        table(HEADER, rows(agg_l)), _plot(agg_l, "fleet_lu_meeker.png", "Lu–Meeker", goals=False),
        f"Fitted noise levels over the {len(lm_fits)} Lu–Meeker fits: {_noise_line(lm_fits)}.",
        *([seeds_paragraph("Lu–Meeker", seeds_l, LU_MEEKER_SEED_OFFSETS)] if seeds_l else []),
        "For information, the same goal check on Lu–Meeker (the goals were set for Virkler; "
        f"{len(lm_specs)} paths give coverage steps of 1/{len(lm_specs)}):\n\n" + lm_goals,
        refusals_paragraph({"Virkler": refused_v, "Lu–Meeker": refused_l}),
    ])

    def line(ds: str, aggs: dict, m: str) -> str:
        f, i = aggs["fleet", m], aggs["independent", m]
        e = lambda a: "/".join(fmt(a[x]["err"]) for x in FRACTIONS)  # noqa: E731
        c = lambda a: "/".join(fmt(a[x]["cov"]) for x in FRACTIONS)  # noqa: E731
        return f"fleet {ds} {m}: med rel err 25/50/75% fleet {e(f)} indep {e(i)}; cov90 fleet {c(f)} indep {c(i)}"

    summary = [line("virkler", agg_v, m) for m in methods] + [line("lu_meeker", agg_l, m) for m in methods]
    summary.append(f"fleet fit: all 68 virkler {full_s:.1f} s; loo median {np.median(vk_times):.1f} s")
    summary.append("guard refusals of real readings: " + refusals_line({"virkler": refused_v, "lu_meeker": refused_l}))
    summary += [f"fleet sharp late in life ({DEFAULT_FLEET_METHOD}): {x}" for x in sharp]
    summary.append("fleet disturbance-only width 25/50/75%: " + "/".join(f"{share[f]:.3f}" for f in FRACTIONS))
    miss = goal_count(agg_v)
    summary.append("fleet goals missed (virkler): " + ", ".join(f"{m} {k}" for m, k in miss.items()))
    for ds, averaged in (("virkler", seeds_v), ("lu_meeker", seeds_l)):
        if averaged:
            worse = worse_than_pf(averaged)
            summary.append(f"fleet {ds} over seeds, worse than pf by > 10 %: "
                           + ("none" if not worse else "; ".join(worse)))
    ca = agg_v.get(("fleet", DEFAULT_FLEET_METHOD))
    head = [f"Fleet one fit on all 68 Virkler panels: {full_s:.1f} s (bound {FIT_BOUND_S:.0f} s)."]
    if ca is not None:
        head.append(f"Fleet prior, `{DEFAULT_FLEET_METHOD}` on Virkler (leave-one-out): median error "
                    + " / ".join(f"{ca[f]['err']:.1%}" for f in FRACTIONS) + ", coverage "
                    + " / ".join(f"{ca[f]['cov']:.2f}" for f in FRACTIONS) + " at 25/50/75 %; goals missed: "
                    f"{miss[DEFAULT_FLEET_METHOD]}.")
    return Section("Fleet learning (leave-one-out)", body, summary, headline=head)
