"""Side by side with NASA's ProgPy on the An–Choi–Kim problem (same data, same N, same run).

ProgPy runs the model of :mod:`bench.progpy_model` through its ``ParticleFilter`` (resampling at
every step, with its default residual resampler and with systematic resampling) and its
``MonteCarlo`` predictor; we run ``pf`` (systematic, ESS-triggered) and the quadrature and
stochastic RUL.  Both start from the same prior (independent normals on log10 C and m, a0 fixed)
and see the same measurements.  Reported: per-update and per-prediction time ratios, and crack
RMSE, posterior sd, 95 % crack-interval coverage, RUL median relative error and 90 % RUL
interval coverage over seeds.
"""

from __future__ import annotations

import math
import time

import numpy as np

from app.estimation import Estimator
from bench.common import A0, Section, fmt, ms_stats, plate_model, simulate_path, table

SIGMA_V, T_EVAL = 0.001, 1500.0
MC_DT = 25.0  # ProgPy MonteCarlo step (cycles): event times are resolved to 25 cycles


def _progpy():
    from filterpy.monte_carlo import residual_resample
    from progpy.predictors import MonteCarlo
    from progpy.state_estimators import ParticleFilter
    from progpy.uncertain_data import MultivariateNormalDist

    from bench.progpy_model import ParisPlateProgPy, systematic_resample

    return ParticleFilter, MonteCarlo, MultivariateNormalDist, ParisPlateProgPy, {
        "residual (default)": residual_resample, "systematic": systematic_resample}


def _prior(MultivariateNormalDist):
    pr = plate_model()["prior"]
    mean = np.array([A0, pr["log10_c"]["mean"], pr["m"]["mean"]])
    return MultivariateNormalDist(["a", "log10_c", "m"], mean,
                                  np.diag([1e-30, pr["log10_c"]["sd"] ** 2, pr["m"]["sd"] ** 2]))


def run_progpy(seed: int, n: int, resample_fcn, predict_samples: int | None) -> dict:
    """One ProgPy filter run (and optionally a MonteCarlo RUL at 1500 cycles) on path ``seed``."""
    ParticleFilter, MonteCarlo, MVN, Model, _ = _progpy()
    np.random.seed(seed)
    path = simulate_path(seed, SIGMA_V, stop=T_EVAL)
    model = Model(measurement_noise={"a_obs": SIGMA_V})
    pf = ParticleFilter(model, _prior(MVN), num_particles=n, t0=0.0, dt=100.0,
                        measurement_noise={"a_obs": SIGMA_V}, resample_fcn=resample_fcn)
    times, mean, sd, lo, hi = [], [], [], [], []
    for c, y in zip(path.cycles, path.measured, strict=True):
        t0 = time.perf_counter()
        pf.estimate(float(c), {}, {"a_obs": float(y)})
        times.append(time.perf_counter() - t0)
        a = np.asarray(pf.particles["a"])
        mean.append(a.mean()), sd.append(a.std()), lo.append(np.quantile(a, 0.025)), hi.append(np.quantile(a, 0.975))
    out = {"update_s": times, "path": path, "mean": mean, "sd": sd, "lo": lo, "hi": hi}
    if predict_samples:
        t0 = time.perf_counter()
        res = MonteCarlo(model).predict(pf.x, n_samples=predict_samples, dt=MC_DT, t0=T_EVAL, horizon=20 * T_EVAL)
        out["predict_s"] = time.perf_counter() - t0
        toe = np.array([np.inf if d["EOL"] is None else d["EOL"] for d in res.time_of_event]) - T_EVAL
        out["rul"] = toe
    return out


def run_ours(seed: int, n: int, predict: bool) -> dict:
    """The same run with our ``pf`` and the quadrature RUL (stochastic timed too)."""
    path = simulate_path(seed, SIGMA_V, stop=T_EVAL)
    est = Estimator.create(plate_model(SIGMA_V), {"method": "pf"}, n_particles=n, seed=seed)
    times, mean, sd, lo, hi = [], [], [], [], []
    for c, y in zip(path.cycles, path.measured, strict=True):
        t0 = time.perf_counter()
        est.update(float(c), float(y))
        times.append(time.perf_counter() - t0)
        s = est.state()["crack_m"]
        mean.append(s["mean"]), sd.append(s["sd"]), lo.append(s["q025"]), hi.append(s["q975"])
    out = {"update_s": times, "path": path, "mean": mean, "sd": sd, "lo": lo, "hi": hi}
    if predict:
        t0 = time.perf_counter()
        dist = est.rul_distribution()
        out["predict_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        est.rul_distribution(mode="stochastic")
        out["predict_stoch_s"] = time.perf_counter() - t0
        out["rul"] = (dist.times, dist.weights)
    return out


def _wquantile(x, w, q):
    order = np.argsort(x)
    cw = np.cumsum(w[order])
    return x[order][np.minimum(np.searchsorted(cw, np.asarray(q) * cw[-1]), x.size - 1)]


def accuracy(runs: list[dict]) -> dict[str, float]:
    """Crack RMSE, mean posterior sd, 95 % crack coverage; RUL median rel. error and 90 % coverage."""
    err, sds, hits, rel, rul_hits = [], [], [], [], []
    for r in runs:
        p = r["path"]
        err += list(np.asarray(r["mean"]) - p.truth)
        sds += list(r["sd"])
        hits += list((np.asarray(r["lo"]) <= p.truth) & (p.truth <= np.asarray(r["hi"])))
        if "rul" in r:
            true = p.eol - T_EVAL
            if isinstance(r["rul"], tuple):
                q05, q50, q95 = _wquantile(*r["rul"], [0.05, 0.5, 0.95])
            else:
                q05, q50, q95 = np.quantile(r["rul"], [0.05, 0.5, 0.95])
            rel.append(abs(q50 - true) / true)
            rul_hits.append(q05 <= true <= q95)
    return {"rmse_mm": 1e3 * float(np.sqrt(np.mean(np.square(err)))), "sd_mm": 1e3 * float(np.mean(sds)),
            "cov95": float(np.mean(hits)), "rul_rel": float(np.median(rel)) if rel else math.nan,
            "rul_cov90": float(np.mean(rul_hits)) if rul_hits else math.nan}


def run(quick: bool) -> Section:
    """Time ratios and accuracy side by side; ProgPy absent → a plain note."""
    try:
        _, _, _, _, resamplers = _progpy()
    except ImportError as exc:
        msg = f"ProgPy is not installed ({exc}); install the `bench` extra to run this comparison."
        return Section("Side by side with ProgPy", msg, [f"progpy: SKIPPED ({exc})"])
    import progpy

    seeds = range(4 if quick else 20)
    n_acc = 1000
    pred_seeds = set(range(2 if quick else 20))
    speed_rows, ratio_lines = [], []
    for n in (1000, 10_000):
        reps = range(2 if quick else 4)
        ours = ms_stats([t for s in reps for t in run_ours(s, n, False)["update_s"][2:]])
        row = [f"{n:,}", ours["median"], ours["p90"]]
        for name, fcn in resamplers.items():
            theirs = ms_stats([t for s in reps for t in run_progpy(s, n, fcn, None)["update_s"][2:]])
            row += [theirs["median"], theirs["p90"], f"{theirs['median'] / ours['median']:.2f}×"]
            ratio_lines.append(f"progpy update N={n} {name.split()[0]}: {theirs['median']:.2f} ms vs ours "
                               f"{ours['median']:.2f} ms (ProgPy/ours = {theirs['median'] / ours['median']:.2f})")
        speed_rows.append(row)
    acc_rows, pred = [], {}
    ours_runs = [run_ours(s, n_acc, s in pred_seeds) for s in seeds]
    a = accuracy(ours_runs)
    pred["ours quadrature"] = ms_stats([r["predict_s"] for r in ours_runs if "predict_s" in r])
    pred["ours stochastic"] = ms_stats([r["predict_stoch_s"] for r in ours_runs if "predict_s" in r])
    acc_rows.append(["Resonance `pf` (systematic, ESS 0.5)", a["rmse_mm"], a["sd_mm"], a["cov95"], a["rul_rel"],
                     a["rul_cov90"]])
    for name, fcn in resamplers.items():
        runs = [run_progpy(s, n_acc, fcn, 1000 if s in pred_seeds else None) for s in seeds]
        a = accuracy(runs)
        pred[f"ProgPy MonteCarlo ({name})"] = ms_stats([r["predict_s"] for r in runs if "predict_s" in r])
        acc_rows.append([f"ProgPy PF, {name}", a["rmse_mm"], a["sd_mm"], a["cov95"], a["rul_rel"], a["rul_cov90"]])
    base = pred["ours quadrature"]["median"]
    pred_rows = [[k, v["median"], v["p90"], v["n"], f"{v['median'] / base:.0f}×"] for k, v in pred.items()]
    mc = pred[f"ProgPy MonteCarlo ({next(iter(resamplers))})"]["median"]
    body = "\n\n".join([
        f"ProgPy {progpy.__version__}. Model: `bench/progpy_model.py`. An–Choi–Kim data, σ_v = 1 mm, "
        f"measurements every 100 cycles to {T_EVAL:.0f}; ProgPy's filter resamples at every step and its "
        f"parameters random-walk (sd 0.01 in log10 C and 0.005 in m per step); ours uses Liu–West. "
        f"ProgPy's growth step is the exact closed form (no sub-steps), ours the engine's integrator.",
        "**Per-update time** (ms, updates 3–15 of each run, %s runs):" % (2 if quick else 4),
        table(["N", "ours median", "ours p90"] + [h for name in resamplers for h in
              (f"ProgPy {name} median", "p90", "ProgPy/ours")], speed_rows),
        f"**Per-prediction time** at N = {n_acc:,} (ms; ProgPy MonteCarlo with 1,000 samples and "
        f"dt = {MC_DT:.0f} cycles; ours over the 1,000 filter particles):",
        table(["predictor", "median", "p90", "runs", "× ours quadrature"], pred_rows),
        f"**Accuracy** over {len(seeds)} seeds at N = {n_acc:,} (crack metrics over all 15 steps; "
        f"RUL at {T_EVAL:.0f} cycles over {len(pred_seeds)} seeds):",
        table(["filter", "crack RMSE (mm)", "posterior sd (mm)", "95 % coverage", "RUL median rel. err.",
               "RUL 90 % coverage"], acc_rows),
    ])
    summary = ratio_lines + [f"progpy predict: MonteCarlo {mc:.0f} ms vs ours quadrature {base:.2f} ms "
                             f"(ratio {mc / base:.0f})"]
    summary += [f"progpy accuracy {r[0]}: RMSE {fmt(r[1])} mm, cov95 {fmt(r[3])}, RUL cov90 {fmt(r[5])}"
                for r in acc_rows]
    return Section("Side by side with ProgPy", body, summary, headline=ratio_lines + summary[-4:])
