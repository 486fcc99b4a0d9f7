"""Real data (issue §5): Virkler (1979) panels and Lu–Meeker (1993) Alloy-A paths.

For each specimen the methods stream its readings (Virkler: every 4th of the 164 levels) and, at
the last reading before 25 %, 50 % and 75 % of the specimen's observed life, predict the RUL to
the failure crack (quadrature mode, quantiles 0.05/0.5/0.95).  The truth is the observed life
minus the prediction time.  Priors are a leave-one-out fit: the mean and sd of the secant-method
Paris constants of the *other* specimens (independent normals), which is what a user with a
fleet of such panels would do; the initial crack prior is the first reading's nominal length
with sd = σ_v.  Both Liu–West kernels are run (SPEC §3) for the methods that use one.
"""

from __future__ import annotations

import numpy as np

from app.estimation import Estimator
from app.estimation.fleet.validation import interval_score
from app.estimation.metrics import alpha_lambda_accuracy
from app.estimation.rul.summary import summarise_rul
from bench import datasets
from bench.common import Section, fmt, guarded_update, new_component, pyplot, savefig, table

FRACTIONS = (0.25, 0.5, 0.75)
CONFIGS = [("pf", "joint"), ("pf", "marginal"), ("pf_mh", "joint"), ("pf_mh", "marginal"),
           ("pf_upi", "joint"), ("pf_upi", "marginal"), ("coupling_aware", "joint"),
           ("coupling_aware", "marginal"), ("resample_move", "–")]
VIRKLER_SIGMA_V = 1e-4       # 0.1 mm: the reading resolution of an optical crack measurement
LU_MEEKER_SIGMA_V = 0.005 * datasets.INCH  # digitised to ~0.01 in: σ_v = 0.005 in ≈ 0.13 mm
VIRKLER_STRIDE = 4


def predict_specimen(spec: datasets.Specimen, base: dict, prior: dict, sigma_v: float, method: str,
                     kernel: str, n: int, a_crit: float, seed: int) -> list[dict]:
    """Stream one specimen; a prediction record at each life fraction."""
    life = datasets.crossing_cycles(spec, a_crit)
    model = dict(base, measurement_noise_m=sigma_v,
                 prior={"crack_m": {"mean": float(spec.crack_m[0]), "sd": sigma_v}, **prior})
    est_cfg = {"method": method} | ({"liu_west": kernel} if kernel in ("joint", "marginal") else {})
    est = Estimator.create(model, new_component(model, est_cfg), n_particles=n, seed=seed)
    out, k = [], 0
    tally = [0, 0]
    for f in FRACTIONS:
        while k < len(spec.cycles) and spec.cycles[k] <= f * life:
            guarded_update(est, float(spec.cycles[k]), float(spec.crack_m[k]), tally)
            k += 1
        dist = est.rul_distribution()
        s = summarise_rul(dist, est.cycles, (0.05, 0.5, 0.95))
        q = s["rul_cycles"]["quantiles"]
        true = life - est.cycles
        med = q["0.5"] if q["0.5"] is not None else np.inf
        lo, hi = q["0.05"] or 0.0, q["0.95"] if q["0.95"] is not None else np.inf
        out.append({"fraction": f, "true": true, "median": med, "rel": abs(med - true) / true,
                    "covered": lo <= true <= hi, "score": interval_score(lo, hi, true) / true,
                    "alpha": alpha_lambda_accuracy(dist, true, 0.2)["accurate"], "refused": tally[0]})
    return out


def evaluate(specs: list[datasets.Specimen], base: dict, sigma_v: float, n: int, configs) -> dict:
    """{(method, kernel): list of prediction records over specimens}."""
    a_crit = base["critical_crack_m"]
    specs = [s for s in specs if datasets.crossing_cycles(s, a_crit) is not None]
    priors = datasets.loo_priors([datasets.paris_fit(s, base) for s in specs])
    res = {}
    for method, kernel in configs:
        recs = []
        for i, (s, p) in enumerate(zip(specs, priors, strict=True)):
            recs += predict_specimen(s, base, p, sigma_v, method, kernel, n, a_crit, seed=i)
        res[method, kernel] = recs
    return res


def refused_text(res_v: dict, res_l: dict) -> str:
    """Readings the default guard refused per data set and configuration (the last record of a
    specimen carries its count), or "none"."""
    parts = []
    for ds, res in (("Virkler", res_v), ("Lu–Meeker", res_l)):
        for (method, kernel), recs in res.items():
            count = sum(r["refused"] for r in recs if r["fraction"] == FRACTIONS[-1])
            if count:
                parts.append(f"{ds} {method}/{kernel} {count}")
    return ", ".join(parts) if parts else "none, with every method and kernel on both data sets"


def _rows(res: dict) -> list[list]:
    rows = []
    for (method, kernel), recs in res.items():
        row = [method, kernel]
        for f in FRACTIONS:
            rs = [r for r in recs if r["fraction"] == f]
            row += [float(np.median([r["rel"] for r in rs])), float(np.mean([r["covered"] for r in rs]))]
        allr = recs
        row += [float(np.mean([r["covered"] for r in allr])), float(np.mean([r["alpha"] for r in allr]))]
        rows.append(row)
    return rows


def _plot(rows: list[list], name: str, title: str) -> str:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    labels = [f"{r[0]}\n{r[1]}" for r in rows]
    x = np.arange(len(rows))
    for j, f in enumerate(FRACTIONS):
        axes[0].bar(x + (j - 1) * 0.27, [r[2 + 2 * j] for r in rows], 0.27, label=f"{f:.0%} of life")
        axes[1].bar(x + (j - 1) * 0.27, [r[3 + 2 * j] for r in rows], 0.27, label=f"{f:.0%} of life")
    axes[1].axhline(0.9, color="k", ls="--", lw=1)
    axes[0].set(ylabel="median |relative RUL error|", title=title)
    axes[1].set(ylabel="90 % interval coverage", ylim=(0, 1.05), title=title)
    for ax in axes:
        ax.set_xticks(x, labels, fontsize=7)
        ax.legend(fontsize=7)
    return savefig(fig, name)


def _score_rows(res: dict) -> list[list]:
    """Per configuration and life fraction: the mean 90 % interval score (Gneiting–Raftery) relative to the
    true RUL, the judge of width against coverage (a narrow interval that misses pays 2/α per cycle)."""
    return [[method, kernel] + [float(np.mean([r["score"] for r in recs if r["fraction"] == f])) for f in FRACTIONS]
            for (method, kernel), recs in res.items()]


#: the default method without a fleet, and what it is judged against (issue 37: the same priors ``pf`` gets)
DEFAULT_CONFIG, BASELINE_CONFIG = ("coupling_aware", "marginal"), ("pf", "marginal")
COVERAGE_BAND = (0.85, 0.97)


def default_goal_lines(rows: list[list], scores: list[list]) -> list[str]:
    """Whether the default method, without a fleet, is honest on Virkler: at each life fraction its median
    error and its mean interval score no worse than ``pf``'s with the same priors and kernel, and its 90 %
    coverage inside :data:`COVERAGE_BAND`."""
    by = {(r[0], r[1]): r for r in rows}
    sc = {(r[0], r[1]): r for r in scores}
    if DEFAULT_CONFIG not in by or BASELINE_CONFIG not in by:
        return []
    d, b, ds, bs = by[DEFAULT_CONFIG], by[BASELINE_CONFIG], sc[DEFAULT_CONFIG], sc[BASELINE_CONFIG]
    lines = []
    for j, f in enumerate(FRACTIONS):
        err, err_pf, cov = d[2 + 2 * j], b[2 + 2 * j], d[3 + 2 * j]
        score, score_pf = ds[2 + j], bs[2 + j]
        checks = [("median error", err <= err_pf, f"{err:.3f} against pf {err_pf:.3f}"),
                  ("coverage", COVERAGE_BAND[0] <= cov <= COVERAGE_BAND[1],
                   f"{cov:.3f} in [{COVERAGE_BAND[0]}, {COVERAGE_BAND[1]}]"),
                  ("interval score", score <= score_pf, f"{score:.3f} against pf {score_pf:.3f}")]
        for name, ok, text in checks:
            lines.append(f"{'goal met' if ok else 'MISS'}: {f:.0%} of life, {name}: {text}")
    return lines


#: filter-seed offsets the default method is judged over (the first is the tables' own run): one seed per
#: panel moves ``pf``'s mean interval score at 25 % of life by up to ±0.015 (0.806–0.834 over these four),
#: as much as the margins being judged
GOAL_SEED_OFFSETS = (0, 1000, 2000, 3000)
#: ``pf_upi`` is held within this relative margin of ``pf``'s median error (issue 37, part 4)
PF_UPI_TOLERANCE = 0.10


def seed_mean_rows(runs: list[list[list]]) -> list[list]:
    """Rows of the same configurations over several filter seeds: each numeric cell the mean over the runs."""
    out = []
    for same in zip(*runs, strict=True):
        keys = {tuple(r[:2]) for r in same}
        if len(keys) != 1:
            raise ValueError(f"runs list different configurations: {sorted(keys)}")
        out.append(list(same[0][:2]) + [float(np.mean(col)) for col in list(zip(*same, strict=True))[2:]])
    return out


def pf_upi_lines(rows: list[list], kernel: str = "marginal") -> list[str]:
    """Whether ``pf_upi`` is within :data:`PF_UPI_TOLERANCE` of ``pf``'s median error at every stage (same
    priors and kernel)."""
    by = {(r[0], r[1]): r for r in rows}
    upi, pf = by.get(("pf_upi", kernel)), by.get(("pf", kernel))
    if upi is None or pf is None:
        return []
    lines = []
    for j, f in enumerate(FRACTIONS):
        err, ref = upi[2 + 2 * j], pf[2 + 2 * j]
        ok = err <= (1 + PF_UPI_TOLERANCE) * ref
        lines.append(f"{'goal met' if ok else 'MISS'}: pf_upi at {f:.0%} of life, median error {err:.3f} against "
                     f"pf {ref:.3f} ({err / ref - 1:+.0%}, at most {PF_UPI_TOLERANCE:+.0%})")
    return lines


HEADER = ["method", "kernel"] + [h for f in FRACTIONS for h in (f"{f:.0%} med. rel. err.", f"{f:.0%} cov90")] \
    + ["cov90 all", "α–λ (α=0.2)"]


def run(quick: bool) -> Section:
    try:
        vk, lm = datasets.virkler(), datasets.lu_meeker()
    except FileNotFoundError as exc:
        return Section("Real data", f"**Real data absent**: {exc}. Nothing was run.", [f"real data: ABSENT ({exc})"])
    n = 1000 if quick else 5000
    vk_sub = [datasets.Specimen(s.name, s.cycles[::VIRKLER_STRIDE], s.crack_m[::VIRKLER_STRIDE]) for s in vk]
    if quick:
        vk_sub, configs = vk_sub[:6], [c for c in CONFIGS if c[0] in ("pf", "coupling_aware")]
    else:
        configs = CONFIGS
    # Life and LOO fits use every reading; the filter sees every 4th.
    full = {s.name: s for s in vk}
    res_v = evaluate_virkler(vk_sub, full, n, configs)
    res_l = evaluate(lm, datasets.LU_MEEKER_MODEL, LU_MEEKER_SIGMA_V, n, configs)
    rows_v, rows_l = _rows(res_v), _rows(res_l)
    scores_v, scores_l = _score_rows(res_v), _score_rows(res_l)
    score_header = ["method", "kernel"] + [f"{f:.0%} interval score / true" for f in FRACTIONS]
    judged = [DEFAULT_CONFIG, BASELINE_CONFIG]
    offsets = GOAL_SEED_OFFSETS[:1] if quick else GOAL_SEED_OFFSETS
    run_rows, run_scores = [_only(rows_v, judged)], [_only(scores_v, judged)]
    for off in offsets[1:]:
        res = evaluate_virkler(vk_sub, full, n, judged, seed_offset=off)
        run_rows.append(_rows(res))
        run_scores.append(_score_rows(res))
    goals = default_goal_lines(seed_mean_rows(run_rows), seed_mean_rows(run_scores))
    seed_rows = [[*r[:2], *(x for j in range(len(FRACTIONS)) for x in (r[2 + 2 * j], r[3 + 2 * j], s[2 + j]))]
                 for r, s in zip(seed_mean_rows(run_rows), seed_mean_rows(run_scores), strict=True)]
    upi = pf_upi_lines(rows_v)
    n_lm = len(next(iter(res_l.values()))) // len(FRACTIONS)
    verdict = kernel_verdict(rows_v)
    body = "\n\n".join([
        f"**Virkler, Hillberry & Goel (1979)**: {len(vk_sub)} of 68 panels, every {VIRKLER_STRIDE}th reading "
        f"(≈ {int(np.mean([len(s.cycles) for s in vk_sub]))} per panel), N = {n:,}, σ_v = 0.1 mm, default "
        f"σ_w = 0.05 per 1,000 cycles and σ_u = 0.1 (with the memory of 10,000 cycles a new `pf_upi` or "
        f"`coupling_aware` component gets); mt panel W = 152.4 mm, B = 2.54 mm, Δσ = 48.28 MPa, "
        f"R = 0.2, a_crit = 49.8 mm. Priors: leave-one-out secant fits of the other panels (all 164 readings).",
        table(HEADER, rows_v), _plot(rows_v, "virkler_accuracy.png", "Virkler 2024-T3"),
        "**Interval score** (Gneiting–Raftery, of the 5–95 % interval, relative to the true RUL; mean over the "
        "panels; lower is better: the width plus 2/0.1 times the miss when the truth falls outside):",
        table(score_header, scores_v),
        f"**The default method without a fleet** (issue 37: `{DEFAULT_CONFIG[0]}` with its default kernel against "
        f"`{BASELINE_CONFIG[0]}` with the same priors and kernel, each figure the mean over {len(offsets)} filter "
        f"seed{'s' if len(offsets) > 1 else ''} (the tables' and moved by "
        f"{', '.join(f'{o:,}' for o in offsets[1:]) or 'nothing'}), since one seed moves `pf`'s interval score "
        f"at 25 % of life by as much as the margins judged; coverage in [{COVERAGE_BAND[0]}, {COVERAGE_BAND[1]}] "
        "— 68 panels give steps of 1/68 = 0.015):",
        table(SEED_HEADER, seed_rows),
        "\n".join(f"* {g}" for g in goals),
        f"**`pf_upi` against `pf`** (issue 37: within {PF_UPI_TOLERANCE:.0%} of `pf`'s median error at every stage, "
        "marginal kernel, the table's run):\n\n" + "\n".join(f"* {g}" for g in upi),
        f"**Liu–West kernel (SPEC §3)**: {verdict}",
        f"**Lu & Meeker (1993) Alloy-A**: the {n_lm} of 21 paths that reach 1.6 in within 120,000 cycles "
        f"(the others are censored and left out), every reading (10,000 cycles apart), N = {n:,}, "
        f"σ_v = 0.005 in; infinite plate with a nominal Δσ = 100 MPa (no geometry is published; the "
        f"leave-one-out fitted C absorbs it).",
        table(HEADER, rows_l), _plot(rows_l, "lu_meeker_accuracy.png", "Lu–Meeker Alloy-A"),
        "Interval score relative to the true RUL (as above):", table(score_header, scores_l),
        f"**Bad-reading guard**: every reading above went through the default guard (`outliers: reject`, 8 "
        f"predictive sds, docs/estimation.md \"Bad readings\"); refused: {refused_text(res_v, res_l)}.",
    ])
    summary = [f"virkler {r[0]}/{r[1]}: med rel err 25/50/75% {fmt(r[2])}/{fmt(r[4])}/{fmt(r[6])}, "
               f"cov90 {fmt(r[3])}/{fmt(r[5])}/{fmt(r[7])}" for r in rows_v]
    summary += [f"lu_meeker {r[0]}/{r[1]}: med rel err 50% {fmt(r[4])}, cov90 all {fmt(r[8])}" for r in rows_l]
    summary.append(f"liu-west verdict: {verdict.split('.')[0]}")
    summary += [f"virkler {r[0]}/{r[1]}: interval score / true 25/50/75% {fmt(r[2])}/{fmt(r[3])}/{fmt(r[4])}"
                for r in scores_v]
    summary += [f"default without a fleet ({len(offsets)} seeds): {g}" for g in goals]
    summary += [f"pf_upi against pf: {g}" for g in upi]
    summary.append(f"guard refusals of real readings: {refused_text(res_v, res_l)}")
    head = ["Virkler, 90 % RUL coverage over the three life fractions: "
            + ", ".join(f"{r[0]}/{r[1]} {r[8]:.2f}" for r in rows_v), f"Liu–West kernel: {verdict}"]
    return Section("Real data", body, summary, headline=head)


def _only(rows: list[list], configs: list[tuple[str, str]]) -> list[list]:
    """The rows of ``configs``, in that order."""
    by = {(r[0], r[1]): r for r in rows}
    return [by[c] for c in configs if c in by]


SEED_HEADER = ["method", "kernel"] + [h for f in FRACTIONS for h in
                                      (f"{f:.0%} med. rel. err.", f"{f:.0%} cov90", f"{f:.0%} interval score / true")]


def evaluate_virkler(subs: list[datasets.Specimen], full: dict, n: int, configs, seed_offset: int = 0) -> dict:
    """Virkler: fits and life from all readings of all 68 panels, filtering on the subsample
    (panel i with filter seed i + ``seed_offset``)."""
    base = datasets.VIRKLER_MODEL
    all_specs = list(full.values())
    fits = {s.name: datasets.paris_fit(s, base) for s in all_specs}
    priors = dict(zip(fits, datasets.loo_priors(list(fits.values())), strict=True))
    res = {}
    for method, kernel in configs:
        recs = []
        for i, s in enumerate(subs):
            sub_life = datasets.Specimen(s.name, np.append(s.cycles, full[s.name].cycles[-1]),
                                         np.append(s.crack_m, full[s.name].crack_m[-1]))
            recs += predict_specimen(sub_life, base, priors[s.name], VIRKLER_SIGMA_V, method, kernel, n,
                                     base["critical_crack_m"], seed=i + seed_offset)
        res[method, kernel] = recs
    return res


def kernel_verdict(rows: list[list]) -> str:
    """Which kernel is better calibrated: mean |coverage − 0.9| over fractions, per method."""
    dev = {}
    for r in rows:
        if r[1] in ("joint", "marginal"):
            dev.setdefault(r[1], []).append(np.mean([abs(r[3 + 2 * j] - 0.9) for j in range(len(FRACTIONS))]))
    if len(dev) < 2:
        return "only one kernel was run."
    j, m = float(np.mean(dev["joint"])), float(np.mean(dev["marginal"]))
    better = "marginal" if m < j else "joint"
    return (f"the {better} kernel is better calibrated on Virkler. Mean |90 % coverage − 0.90| over the "
            f"three life fractions and the methods that use a kernel: joint {j:.3f}, marginal {m:.3f}.")
