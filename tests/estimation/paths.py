"""Synthetic crack paths and filters the estimation tests share (SPEC §3, §4, §7).

The An, Choi & Kim (2013) plate (true m = 3.8, C = 1.5e-10, a0 = 0.01 m, a_crit = 0.05 m) with its
process noise; the plate's growth rate written out and integrated by scipy as an independent
reference; and the duty tests' filter and readings (σ_v = 0.5 mm, the load stepping at 1,000 cycles).
Test modules import these from here rather than from each other.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from app.estimation import Estimator
from app.estimation.config import ModelConfig
from app.estimation.paris import ParisModel
from tests.factories import plate_model as ack_model

METHODS = ["pf", "pf_mh", "pf_upi", "coupling_aware", "resample_move"]
TRUE_LOG10_C, TRUE_M = math.log10(1.5e-10), 3.8
A_CRIT = 0.05


def plate_model(sigma_v: float) -> dict:
    return ack_model(measurement_noise_m=sigma_v)


def true_path(model: ParisModel, rng, sigma_v, shift_at=math.inf, shift=0.0, stop_measuring=math.inf, step=100.0):
    """Measurements every ``step`` cycles and the true end of life (crossing interpolated in the step)."""
    a, t, cycles, truth, ys = np.array([0.01]), 0.0, [], [], []
    while True:
        u = shift if t >= shift_at else 0.0
        a_new, _ = model.transition(a, TRUE_LOG10_C, TRUE_M, u, step, rng)
        if a_new[0] >= A_CRIT:
            return np.array(cycles), np.array(truth), np.array(ys), t + step * (A_CRIT - a[0]) / (a_new[0] - a[0])
        a, t = a_new, t + step
        if t <= stop_measuring:
            cycles.append(t), truth.append(a[0]), ys.append(a[0] + sigma_v * rng.standard_normal())


def plate_rate(load: float):
    """da/dN on the infinite plate under the stress range ``load``, written out."""
    return lambda a, lc, m: 10.0**lc * (load * math.sqrt(math.pi * a)) ** m


def grow(rate, a0: float, lc: float, m: float, cycles: float) -> float:
    """Crack after ``cycles`` at ``rate``, integrated by scipy (an independent reference)."""
    sol = solve_ivp(lambda n, y: [rate(y[0], lc, m)], (0.0, cycles), [a0], method="DOP853", rtol=1e-13, atol=1e-20)
    return float(sol.y[0, -1])


SIGMA_V = 0.0005
STEP_AT, STEP = 1000.0, 1.3  # the load steps by +30 % at 1,000 cycles (the path ends near 2,000)


def estimator(method: str = "coupling_aware", seed: int = 1, n: int = 400, **model) -> Estimator:
    cfg = plate_model(SIGMA_V)
    cfg.update(model)
    return Estimator.create(cfg, {"method": method, "outliers": "accept"}, n_particles=n, seed=seed)


def readings(seed: int, shift: float = 0.0, stop: float = math.inf):
    mdl = ParisModel(ModelConfig.model_validate(plate_model(SIGMA_V)))
    cycles, _, ys, eol = true_path(mdl, np.random.default_rng(seed), SIGMA_V, STEP_AT, shift, stop_measuring=stop)
    return cycles, ys, eol
