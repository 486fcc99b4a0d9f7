"""Fleet size (SPEC §6): how many members a fleet needs before its prior gives a new member honest intervals.

Protocol.  A synthetic fleet is drawn from a known population, every member an infinite plate
(the An–Choi–Kim plate of ``bench/common.py``) whose crack follows the Paris law exactly, in
closed form, with no process noise and no disturbance:

* (log10 C, m) ~ N(:data:`POPULATION_MEAN`, Σ) with sds :data:`POPULATION_SD` and correlation
  :data:`POPULATION_RHO`; white measurement noise of sd :data:`SIGMA_V`;
* each member has :data:`READINGS` readings evenly spaced from cycle 0 to its own life (the
  cycles to a_crit); a fleet member in service has its readings below :data:`IN_SERVICE_M` only.

For each fleet size K and each of ``reps`` draws, a fleet of K members is fitted
(:func:`app.estimation.fleet.fit.fit_fleet`, default settings without the fit's own check), and
``new`` further members drawn from the same population are tracked from their first reading as
components created ``from_fleet`` with the default method would be (``fleet_loo.fleet_configs``;
these fleets show no disturbance, the AIC test drops it, and `coupling_aware` then tracks as
`pf` does).  The reference row (**true prior**) tracks the same members from the population's own
mean and covariance and the true noise levels (σ_v, σ_w at the fit's lower bound 1e-4): what a
perfect fleet fit would give.  Scored at the last reading before 25, 50 and 75 % of life like the
leave-one-out section: median |relative error|, 90 % coverage, median width / true RUL.
"""

from __future__ import annotations

import math

import numpy as np

from app.estimation.fleet.component import ComponentHistory
from app.estimation.fleet.fit import fit_fleet
from app.estimation.fleet.settings import FleetSettings
from bench.common import A0, A_CRIT, DELTA_SIGMA, TRUE_LOG10_C, TRUE_M, Section, fmt, table
from bench.fleet_loo import FRACTIONS, _history_model, aggregate, fleet_configs, track

POPULATION_MEAN = (TRUE_LOG10_C, TRUE_M)
POPULATION_SD = (0.08, 0.04)
POPULATION_RHO = -0.9
SIGMA_V = 1e-4
READINGS = 25
IN_SERVICE_M = 0.04
SIZES = (3, 6, 12, 24, 48)
QUICK_SIZES = (3, 6, 12)
METHOD = "coupling_aware"
N_PARTICLES = 2000
#: the fit's lower bound of σ_w, the closest it gets to the true 0
TRUE_SIGMA_W = 1e-4


def population_cov() -> np.ndarray:
    (s0, s1), r = POPULATION_SD, POPULATION_RHO
    return np.array([[s0 * s0, r * s0 * s1], [r * s0 * s1, s1 * s1]])


def plate_base() -> dict:
    """The members' model without prior and σ_v (``fleet_configs`` adds what a member copies)."""
    return {"geometry": {"type": "infinite_plate"}, "load": {"delta_sigma_mpa": DELTA_SIGMA},
            "critical_crack_m": A_CRIT}


def plate_crack(cycles: np.ndarray, log10_c: float, m: float) -> np.ndarray:
    """Closed-form Paris crack of the infinite plate (ΔK = Δσ√(πa), m ≠ 2) from A0 at cycle 0."""
    k = 1.0 - m / 2.0
    rate = k * 10.0 ** log10_c * (DELTA_SIGMA * math.sqrt(math.pi)) ** m
    return (A0 ** k + rate * cycles) ** (1.0 / k)


def plate_life(log10_c: float, m: float) -> float:
    """Cycles from A0 to A_CRIT (the inverse of :func:`plate_crack`)."""
    k = 1.0 - m / 2.0
    rate = k * 10.0 ** log10_c * (DELTA_SIGMA * math.sqrt(math.pi)) ** m
    return (A_CRIT ** k - A0 ** k) / rate


def draw_members(n: int, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """``n`` members: (true θ, reading cycles, readings, life)."""
    out = []
    for theta in rng.multivariate_normal(POPULATION_MEAN, population_cov(), size=n):
        life = plate_life(*theta)
        cycles = np.linspace(0.0, life, READINGS)
        values = plate_crack(cycles, *theta) + SIGMA_V * rng.standard_normal(READINGS)
        out.append((theta, cycles, values, life))
    return out


def true_prior_fit(fit: dict) -> dict:
    """``fit`` with the population's own prior and the true noise levels in place of the fitted ones."""
    noise = dict(fit["noise"], measurement_noise_m=SIGMA_V, process_noise=TRUE_SIGMA_W, disturbance_scale=0.0,
                 disturbance_memory_cycles=None,
                 without_disturbance={"measurement_noise_m": SIGMA_V, "process_noise": TRUE_SIGMA_W})
    return dict(fit, mean=list(POPULATION_MEAN), cov=population_cov().tolist(), noise=noise)


def size_records(k: int, reps: int, new: int, n: int = N_PARTICLES) -> tuple[dict[str, list[dict]], list[float]]:
    """({"fitted": records, "true": records}, the fitted prior's sd of m per draw) for fleets of ``k``."""
    base = plate_base()
    model = _history_model(base)
    recs: dict[str, list[dict]] = {"fitted": [], "true": []}
    sd_m = []
    for rep in range(reps):
        rng = np.random.default_rng([k, rep])
        members = draw_members(k + new, rng)
        histories = []
        for j, (_, cycles, values, _) in enumerate(members[:k]):
            keep = values < IN_SERVICE_M
            histories.append(ComponentHistory(f"m{j}", model, cycles[keep], values[keep]))
        fit = fit_fleet(histories, FleetSettings(cross_check=False)).to_dict()
        sd_m.append(math.sqrt(fit["cov"][1][1]))
        for j, (_, cycles, values, life) in enumerate(members[k:]):
            for name, f in (("fitted", fit), ("true", true_prior_fit(fit))):
                m_cfg, est = fleet_configs(base, float(values[0]), f, METHOD)
                recs[name] += track(cycles, values, life, m_cfg, est, n, seed=1000 * rep + j)
    return recs, sd_m


def run(quick: bool) -> Section:
    sizes = QUICK_SIZES if quick else SIZES
    reps, new = (3, 5) if quick else (20, 10)
    header = (["K", "prior", "sd(m) of the prior"] + [f"{int(100 * f)}% {c}" for f in FRACTIONS
                                                      for c in ("err", "cov90", "width")])
    rows, summary, aggs = [], [], {}
    for k in sizes:
        recs, sd_m = size_records(k, reps, new)
        for name in ("fitted", "true"):
            agg = aggregate(recs[name])
            aggs[k, name] = agg
            sd = fmt(float(np.median(sd_m)), 3) if name == "fitted" else fmt(POPULATION_SD[1], 3)
            rows.append([k, "fitted" if name == "fitted" else "true prior", sd]
                        + [x for f in FRACTIONS for x in (f"{100 * agg[f]['err']:.1f}%", f"{agg[f]['cov']:.2f}",
                                                          fmt(agg[f]["width"], 3))])
        summary.append(f"fleet size K={k}: cov90 25/50/75% fitted "
                       + "/".join(f"{aggs[k, 'fitted'][f]['cov']:.2f}" for f in FRACTIONS)
                       + " true prior " + "/".join(f"{aggs[k, 'true'][f]['cov']:.2f}" for f in FRACTIONS))
        print("   " + summary[-1], flush=True)
    tracked = reps * new
    body = "\n\n".join([
        f"A synthetic fleet drawn from a known population (infinite plates, exact Paris law, (log10 C, m) "
        f"sds {POPULATION_SD[0]} / {POPULATION_SD[1]}, correlation {POPULATION_RHO}, σ_v = {SIGMA_V * 1e3:g} mm, "
        f"{READINGS} readings per life, fleet members' readings below {IN_SERVICE_M * 1e3:g} mm): for each fleet "
        f"size K, {reps} fleets are drawn and fitted with the default settings, and {tracked} new members per K "
        f"({new} per fleet) are tracked from their first reading as `{METHOD}` members created `from_fleet` "
        f"(N = {N_PARTICLES:,}). **true prior**: the same members from the population's own mean and "
        "covariance and the true noise levels. Columns as in the leave-one-out section; sd(m) of the prior: "
        "the median over the fits of the new member's prior sd of m (true: the population's). With "
        f"{tracked} members a coverage is known to about ±{1.96 * math.sqrt(0.09 / tracked):.2f} (95 %).",
        table(header, rows),
        "What it says is in docs/fleets.md, *Small fleets*.",
    ])
    k_small = 6 if 6 in sizes else sizes[0]
    headline = [f"Fleet size: a new member's 90 % coverage at 25/50/75 % of life, fleet of {k_small}: "
                + "/".join(f"{aggs[k_small, 'fitted'][f]['cov']:.2f}" for f in FRACTIONS)
                + " (true prior " + "/".join(f"{aggs[k_small, 'true'][f]['cov']:.2f}" for f in FRACTIONS) + ")"]
    return Section("Fleet size (synthetic)", body, summary, headline=headline)

