"""Accuracy on synthetic problems (issue §4): all five methods over many seeds.

* **An–Choi–Kim (2013)**: σ_v = 1 mm, measurements every 100 cycles to 1,500, N = 5,000; RUL
  at 1,500 cycles.
* **Task-load shift (coupling)**: same plate and priors, σ_v = 0.2 mm, σ_u = 0.2, the true rate
  jumps by e^0.4 at 1,500 cycles; measurements every 100 cycles, N = 2,000; RUL at 1,800, 2,000
  and 2,200 cycles.

Metrics: crack RMSE (posterior mean vs the true crack at every measurement), RUL median
relative error, 90 % RUL interval coverage, α–λ accuracy (α = 0.2, β = 0.5) and CRPS
(cycles) of the quadrature RUL distribution.
"""

from __future__ import annotations

import math

import numpy as np

from app.estimation import Estimator
from app.estimation.metrics import alpha_lambda_accuracy, crps
from app.estimation.rul.summary import summarise_rul
from bench.common import METHODS, Section, fmt, new_component, plate_model, pyplot, savefig, simulate_path, table

SCENARIOS = {
    "an_choi_kim": {"sigma_v": 0.001, "n": 5000, "scale": None, "shift": 0.0, "stop": 1500.0,
                    "evals": (1500.0,)},
    "load_shift": {"sigma_v": 0.0002, "n": 2000, "scale": 0.2, "shift": 0.4, "stop": math.inf,
                   "evals": (1800.0, 2000.0, 2200.0)},
}


def run_seed(scenario: str, method: str, seed: int, n: int | None = None) -> dict:
    """One data set: crack errors at every step and RUL records at the evaluation times."""
    sc = SCENARIOS[scenario]
    path = simulate_path(seed, sc["sigma_v"], stop=sc["stop"], shift_at=1500.0, shift=sc["shift"])
    model = plate_model(sc["sigma_v"])
    est = Estimator.create(model, new_component(model, {"method": method}), n_particles=n or sc["n"],
                           disturbance_scale=sc["scale"], seed=seed)
    errs, recs = [], []
    for c, a, y in zip(path.cycles, path.truth, path.measured, strict=True):
        est.update(float(c), float(y))
        errs.append(est.state()["crack_m"]["mean"] - a)
        if c in sc["evals"]:
            dist = est.rul_distribution()
            q = summarise_rul(dist, c, (0.05, 0.5, 0.95))["rul_cycles"]["quantiles"]
            true = path.eol - c
            finite = np.isfinite(dist.times)
            recs.append({
                "rel": abs(q["0.5"] - true) / true if q["0.5"] is not None else math.inf,
                "covered": q["0.05"] is not None and q["0.05"] <= true <= (q["0.95"] or math.inf),
                "alpha": alpha_lambda_accuracy(dist, true, 0.2)["accurate"],
                "crps": crps(dist.times[finite], dist.weights[finite], true) if finite.any() else math.nan,
            })
    return {"errs": errs, "recs": recs}


def summarise(runs: list[dict]) -> dict[str, float]:
    errs = np.concatenate([r["errs"] for r in runs])
    recs = [x for r in runs for x in r["recs"]]
    return {"rmse_mm": 1e3 * float(np.sqrt(np.mean(errs ** 2))),
            "rel": float(np.median([x["rel"] for x in recs])),
            "cov90": float(np.mean([x["covered"] for x in recs])),
            "alpha": float(np.mean([x["alpha"] for x in recs])),
            "crps": float(np.nanmean([x["crps"] for x in recs]))}


def run(quick: bool) -> Section:
    n_seeds = 5 if quick else 40
    res = {(s, m): summarise([run_seed(s, m, k, 1000 if quick else None) for k in range(n_seeds)])
           for s in SCENARIOS for m in METHODS}
    parts, summary = [], []
    for s in SCENARIOS:
        rows = [[m, res[s, m]["rmse_mm"], res[s, m]["rel"], res[s, m]["cov90"], res[s, m]["alpha"],
                 res[s, m]["crps"]] for m in METHODS]
        parts += [f"**{s}** ({n_seeds} seeds, N = {1000 if quick else SCENARIOS[s]['n']:,}):",
                  table(["method", "crack RMSE (mm)", "RUL median rel. err.", "90 % coverage",
                         "α–λ accuracy", "CRPS (cycles)"], rows)]
        summary += [f"synthetic {s} {m}: RMSE {fmt(r[1])} mm, rel err {fmt(r[2])}, cov90 {fmt(r[3])}, "
                    f"alpha-lambda {fmt(r[4])}, CRPS {fmt(r[5])}" for m, *_ in rows for r in [rows[METHODS.index(m)]]]
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    x = np.arange(len(METHODS))
    for j, s in enumerate(SCENARIOS):
        for ax, key, lab in zip(axes, ("rel", "cov90", "crps"), ("RUL median rel. error", "90 % coverage",
                                                                 "CRPS (cycles)"), strict=True):
            ax.bar(x + (j - 0.5) * 0.4, [res[s, m][key] for m in METHODS], 0.4, label=s)
            ax.set(ylabel=lab)
    axes[1].axhline(0.9, color="k", ls="--", lw=1)
    for ax in axes:
        ax.set_xticks(x, METHODS, rotation=30, fontsize=8)
        ax.legend(fontsize=7)
    parts.append(savefig(fig, "synthetic_accuracy.png"))
    intro = ("True paths are drawn with the engine's own transition (increment noise σ_w = 0.05), seed k "
             "gives the same data to every method. Each method runs with the settings a new component of the service "
             "gets (`pf_upi`, `coupling_aware`: a disturbance memory of 10·ΔN_ref). RUL by quadrature.")
    head = [f"{s}: 90 % RUL coverage " + ", ".join(f"{m} {res[s, m]['cov90']:.2f}" for m in METHODS)
            for s in SCENARIOS]
    return Section("Accuracy on synthetic problems", "\n\n".join([intro] + parts), summary, headline=head)
