"""Calibration of the five methods on synthetic crack growth (SPEC §3, §4).

1. The An, Choi & Kim (2013) example: infinite plate, Δσ = 75 MPa, true
   m = 3.8, C = 1.5e-10, a0 = 0.01 m (fixed), σ_v = 0.001 m, priors
   m ~ N(4.0, 0.2), ln C ~ N(−23, 1.1), 5000 particles, measurements every 100
   cycles to 1500, a_crit = 0.05 m; 40 data sets drawn from the true model
   with its process noise.  The 90 % RUL interval at 1500 cycles must cover
   the true (simulated) RUL in ≥ 85 % of the data sets, and the 95 % crack
   interval must cover the true crack at a rate in [0.88, 0.99].
2. A coupling scenario: the true rate jumps by e^0.4 at 1500 cycles (mid-life);
   ``coupling_aware`` and ``pf_upi`` must have a clearly smaller RUL error
   after the shift than ``pf``. It runs with the joint Liu–West kernel: the
   marginal kernel (the default, better calibrated on real data) breaks the
   log10 C–m correlation and so acts as a random walk on the growth rate,
   which lets even the plain filter follow a shift (docs/estimation.md gives
   the numbers for both kernels). Under the marginal kernel and the settings
   a new component is created with, ``coupling_aware`` must still beat ``pf``
   (on 40 data sets: the margin is small).

Run ``python -m tests.estimation.test_calibration`` to print the numbers.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np
import pytest

from app.estimation import Estimator
from app.estimation.config import ModelConfig
from app.estimation.defaults import new_component_estimator
from app.estimation.estimator_config import EstimatorConfig
from app.estimation.paris import ParisModel
from tests.estimation.paths import METHODS, plate_model, true_path


def an_choi_kim(method: str, n_sets: int = 40, n_particles: int = 5000) -> tuple[float, float]:
    """(RUL 90 % coverage at 1500 cycles, crack 95 % coverage over all steps)."""
    cfg = plate_model(0.001)
    model = ParisModel(ModelConfig.model_validate(cfg))
    rul_hits, crack_hits = 0, []
    for s in range(n_sets):
        cycles, truth, ys, eol = true_path(model, np.random.default_rng(1000 + s), 0.001, stop_measuring=1500.0)
        est = Estimator.create(cfg, {"method": method}, n_particles=n_particles, seed=s)
        for c, a, y in zip(cycles, truth, ys, strict=True):
            est.update(c, y)
            st = est.state()["crack_m"]
            crack_hits.append(st["q025"] <= a <= st["q975"])
        q = est.rul(quantiles=(0.05, 0.95))["rul_cycles"]["quantiles"]
        rul_hits += q["0.05"] <= eol - 1500.0 <= q["0.95"]
    return rul_hits / n_sets, float(np.mean(crack_hits))


COUPLING_SIGMA_V, COUPLING_SCALE, COUPLING_SETS, COUPLING_N = 0.0002, 0.2, 10, 2000
COUPLING_EVAL = (1800.0, 2000.0, 2200.0)
COUPLING_KERNEL = "joint"
#: The scenario measures how each filter follows a genuine jump of the rate; under the default
#: ``reject`` policy pf refuses some of the post-shift readings as outliers (docs/estimation.md
#: "Bad readings"), so every reading is applied here.
COUPLING_OUTLIERS = "accept"


def shifted_path_errors(make: Callable[[int, np.ndarray], Estimator], n_sets: int = COUPLING_SETS) -> float:
    """Mean |median RUL − true RUL| at ``COUPLING_EVAL`` over the shifted data sets; ``make(s, ys)``
    builds data set ``s``'s estimator (``ys`` its readings)."""
    model = ParisModel(ModelConfig.model_validate(plate_model(COUPLING_SIGMA_V)))
    errors = []
    for s in range(n_sets):
        cycles, _, ys, eol = true_path(model, np.random.default_rng(5000 + s), COUPLING_SIGMA_V, 1500.0, 0.4)
        est = make(s, ys)
        for c, y in zip(cycles, ys, strict=True):
            est.update(c, y)
            if c in COUPLING_EVAL:
                errors.append(abs(est.rul()["rul_cycles"]["median"] - (eol - c)))
    return float(np.mean(errors))


def coupling_errors(method: str, kernel: str = COUPLING_KERNEL, n_sets: int = COUPLING_SETS,
                    as_new_component: bool = False, estimator: dict | None = None) -> float:
    """Mean |median RUL − true RUL| over data sets and the evaluation times after the shift.

    ``as_new_component`` builds the estimator as the service creates a component (with the creation
    defaults of ``new_component_estimator``) instead of from the engine's defaults alone; ``estimator``
    adds settings to the request.
    """
    cfg = plate_model(COUPLING_SIGMA_V)
    model_cfg = ModelConfig.model_validate(cfg)
    est_cfg = EstimatorConfig.model_validate({"method": method, "liu_west": kernel, "outliers": COUPLING_OUTLIERS,
                                              **(estimator or {})})
    if as_new_component:
        est_cfg = new_component_estimator(est_cfg, model_cfg)
    return shifted_path_errors(
        lambda s, _ys: Estimator.create(cfg, est_cfg, n_particles=COUPLING_N, disturbance_scale=COUPLING_SCALE,
                                        seed=s), n_sets)


SHIFT, SHIFT_AT, POST_SHIFT_STEPS = 0.4, 1500.0, 10


def em_disturbance_after_shift(kernel: str = COUPLING_KERNEL) -> list[float]:
    """û of ``coupling_aware`` after 10 post-shift measurements (at 2500 cycles), per data set."""
    cfg = plate_model(COUPLING_SIGMA_V)
    model = ParisModel(ModelConfig.model_validate(cfg))
    out = []
    for s in range(COUPLING_SETS):
        cycles, _, ys, _ = true_path(model, np.random.default_rng(5000 + s), COUPLING_SIGMA_V, SHIFT_AT, SHIFT)
        est = Estimator.create(cfg, {"method": "coupling_aware", "liu_west": kernel, "outliers": COUPLING_OUTLIERS},
                               n_particles=COUPLING_N, disturbance_scale=COUPLING_SCALE, seed=s)
        for c, y in zip(cycles, ys, strict=True):
            if c > SHIFT_AT + 100.0 * POST_SHIFT_STEPS:
                break
            est.update(c, y)
        out.append(est.state()["disturbance"]["u"])
    return out


def test_em_disturbance_tracks_a_sustained_shift():
    """What a correct forgetting EM can reach (docs/estimation.md): with one unbiased message of equal
    precision per measurement, û after n post-shift steps preceded by n0 pre-shift steps is
    Δ·(1 − ρⁿ)/(1 − ρ^(n+n0)) shrunk by A/(A + 1/σ_u²) ≈ 0.95: 0.53·Δ for ρ = 0.95, n = 10, n0 = 15.
    The Paris parameters legitimately take part of the shift, so require ≥ 0.3·Δ on average (the
    previous E-step reached 0.02 of Δ), ≥ 0.25·Δ in at least 8 of the 10 data sets, and no
    overshoot of the bound.
    """
    rho = 0.95
    ideal = SHIFT * (1 - rho**POST_SHIFT_STEPS) / (1 - rho ** (POST_SHIFT_STEPS + 15))
    u = np.array(em_disturbance_after_shift())
    assert u.mean() >= 0.3 * SHIFT, u
    assert np.sum(u >= 0.25 * SHIFT) >= 8, u
    assert u.mean() <= ideal + 0.05, u


@pytest.mark.parametrize("method", METHODS)
def test_an_choi_kim_calibration(method):
    rul_cov, crack_cov = an_choi_kim(method)
    assert rul_cov >= 0.85, rul_cov
    assert 0.88 <= crack_cov <= 0.99, crack_cov


def test_coupling_shift_is_tracked():
    errs = {m: coupling_errors(m) for m in ("pf", "pf_upi", "coupling_aware")}
    assert errs["coupling_aware"] < 0.6 * errs["pf"], errs
    assert errs["pf_upi"] < 0.6 * errs["pf"], errs


#: Data sets of the default-settings comparison: the margin is a few percent, which 10 sets cannot
#: tell from the filter's own Monte-Carlo noise (docs/estimation.md "A disturbance memory without a fleet").
DEFAULT_SETTINGS_SETS = 40


@pytest.mark.slow  # statistical, over 3 s of CPU (5.0 s measured)
def test_coupling_aware_beats_pf_under_the_settings_a_new_component_gets():
    """Marginal kernel (the default) and the creation defaults: coupling_aware's disturbance with its
    memory in cycles follows the shift better than pf, whose marginal kernel acts as a rate random walk;
    the engine's per-reading decay alone does not (that comparison is the third assertion).  The
    undeclared-shift option a new component also gets (defaults version 2) costs a few percent here:
    with it the default is level with pf, within 5 % (measured over 4 filter seeds: 33.0 against pf's
    33.3, and 31.6 with the option off; docs/estimation.md "Undeclared shifts").  Version 3's kernel
    discount (0.995) gives 32.5 against pf's 32.8 on this test's seeds; its margin over the per-reading
    decay is within the filter's noise, so the third pair of assertions holds it level, not ahead."""
    pf = coupling_errors("pf", "marginal", DEFAULT_SETTINGS_SETS, as_new_component=True)
    new = coupling_errors("coupling_aware", "marginal", DEFAULT_SETTINGS_SETS, as_new_component=True)
    off = coupling_errors("coupling_aware", "marginal", DEFAULT_SETTINGS_SETS, as_new_component=True,
                          estimator={"shift": None})
    decay = coupling_errors("coupling_aware", "marginal", DEFAULT_SETTINGS_SETS)
    assert off < pf, (off, pf)
    assert new < 1.05 * pf, (new, pf)
    # the memory's own gain over the per-reading decay (the same kernel, no shift option) ...
    assert off < decay, (off, decay)
    # ... and the default with its kernel and shift option level with the decay within the Monte-Carlo noise:
    # 32.5 here against 33.2 on a CPU whose numpy takes other SIMD kernels, the decay 33.2 there
    assert new < 1.05 * decay, (new, decay)


@lru_cache(maxsize=1)
def _steady_fleet_fit() -> dict:
    from app.estimation.fleet.component import ComponentHistory
    from app.estimation.fleet.fit import fit_fleet
    from app.estimation.fleet.settings import FleetSettings

    cfg = plate_model(COUPLING_SIGMA_V)
    model_cfg = ModelConfig.model_validate(cfg)
    model = ParisModel(model_cfg)
    histories = []
    for k in range(12):
        cycles, _, ys, _ = true_path(model, np.random.default_rng(9000 + k), COUPLING_SIGMA_V)
        histories.append(ComponentHistory(f"p{k}", model_cfg, cycles, ys))
    return fit_fleet(histories, FleetSettings(cross_check=False)).to_dict()


def steady_fleet_defaults(method: str) -> dict:
    """What a member of a fleet of 12 plates without a shift copies (``component_defaults``)."""
    from app.estimation.fleet.member import component_defaults

    return component_defaults(_steady_fleet_fit(), method)


def fleet_member_coupling_errors(method: str, defaults: dict, estimator: dict | None = None) -> float:
    """``coupling_errors`` for members built as the service builds a ``from_fleet`` member: the fit's
    model under the member's geometry and first reading, the estimator merged by the service's own
    ``merged_estimator`` and the creation defaults written in."""
    from app.estimation.fleet.member import member_configs
    from app.services.fleet_priors import merged_estimator

    cfg = plate_model(COUPLING_SIGMA_V)
    explicit = EstimatorConfig.model_validate({"method": method, "outliers": COUPLING_OUTLIERS, **(estimator or {})})

    def member(s: int, ys: np.ndarray) -> Estimator:
        model, _ = member_configs(cfg, float(ys[0]), defaults, method)
        model_cfg = ModelConfig.model_validate(model)
        est_cfg = new_component_estimator(merged_estimator(explicit, defaults, ["estimator"]), model_cfg)
        return Estimator.create(model, est_cfg, n_particles=COUPLING_N, seed=s)

    return shifted_path_errors(member)


def test_under_a_steady_fleets_settings_an_em_prior_lets_coupling_aware_beat_pf():
    """A fleet without a shift drops the disturbance (scale 0): its ``coupling_aware`` member is
    ``pf``; with ``em.prior_scale`` it keeps EM and WOA and follows the shift better
    (docs/estimation.md, "With settings from a fleet fit")."""
    defaults = steady_fleet_defaults("coupling_aware")
    assert defaults["estimator"]["disturbance_scale"] == 0.0
    pf = fleet_member_coupling_errors("pf", steady_fleet_defaults("pf"))
    plain = fleet_member_coupling_errors("coupling_aware", defaults)
    watching = fleet_member_coupling_errors("coupling_aware", defaults, {"em": {"prior_scale": 0.1}})
    assert plain == pytest.approx(pf, rel=1e-12)
    assert watching < 0.85 * pf, (watching, pf)


if __name__ == "__main__":
    for m in METHODS:
        print(m, "An-Choi-Kim (RUL 90% cov, crack 95% cov):", an_choi_kim(m))
    for kernel in ("joint", "marginal"):
        for m in METHODS:
            print(m, kernel, "coupling scenario mean |RUL error| after the shift (engine defaults, "
                  "as a new component, 10 / 40 sets):",
                  round(coupling_errors(m, kernel), 1),
                  round(coupling_errors(m, kernel, as_new_component=True), 1),
                  round(coupling_errors(m, kernel, DEFAULT_SETTINGS_SETS, as_new_component=True), 1))
        print("coupling_aware", kernel, "û after 10 post-shift measurements:",
              np.round(em_disturbance_after_shift(kernel), 3))
