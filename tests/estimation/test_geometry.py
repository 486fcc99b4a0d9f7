"""Geometry factors and the critical crack length (SPEC §3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from app.estimation.bounds import STORED
from app.estimation.config import ModelConfig
from app.estimation.geometry import (
    compact_tension_factor,
    critical_crack_length,
    delta_k_compact_tension,
    delta_k_infinite_plate,
    delta_k_middle_tension,
    make_geometry,
)

PRIOR = {"crack_m": {"mean": 0.012}, "log10_c": {"mean": -11.0}, "m": {"mean": 3.0}}


def config(geometry: dict, load: dict, **extra) -> ModelConfig:
    body = {"geometry": geometry, "load": load, "prior": PRIOR, "measurement_noise_m": 1e-4}
    body.setdefault("critical_crack_m", None)
    body.update(extra)
    if body["critical_crack_m"] is None and "fracture_toughness_mpa_sqrt_m" not in body:
        body["critical_crack_m"] = 0.02
    return ModelConfig.model_validate(body)


CT = {"type": "ct", "width_m": 0.05, "thickness_m": 0.0125}
MT = {"type": "mt", "width_m": 0.1524, "thickness_m": 0.00254}
PLATE = {"type": "infinite_plate"}


def ct_factor_by_hand(alpha: float) -> float:
    poly = 0.886 + 4.64 * alpha - 13.32 * alpha**2 + 14.72 * alpha**3 - 5.6 * alpha**4
    return (2 + alpha) / (1 - alpha) ** 1.5 * poly


def test_ct_factor_matches_polynomial_on_validity_range():
    alphas = [0.2 + 0.05 * k for k in range(15)]  # 0.2 ... 0.9
    got = compact_tension_factor(np.array(alphas))
    for a, g in zip(alphas, got, strict=True):
        assert g == pytest.approx(ct_factor_by_hand(a), rel=1e-12)


@pytest.mark.parametrize(
    "alpha,table",
    # f(a/W) of the C(T) specimen as tabulated (2 decimals) in ASTM E399; E647 uses
    # the same expression for ΔK.
    [(0.450, 8.34), (0.475, 8.96), (0.500, 9.66), (0.525, 10.45), (0.550, 11.36)],
)
def test_ct_factor_matches_published_table(alpha, table):
    assert float(compact_tension_factor(alpha)) == pytest.approx(table, abs=0.006)


def test_ct_delta_k_units_newtons_to_mpa_sqrt_m():
    g = make_geometry(config(CT, {"delta_p_n": 10_000.0}))
    a = 0.025  # α = 0.5
    expected = 0.01 / (0.0125 * math.sqrt(0.05)) * ct_factor_by_hand(0.5)
    assert float(g.delta_k(a)) == pytest.approx(expected, rel=1e-12)
    assert float(delta_k_compact_tension(a, 0.01, 0.0125, 0.05)) == pytest.approx(expected, rel=1e-12)
    assert g.lower_limit_m == pytest.approx(0.01) and g.upper_limit_m == pytest.approx(0.0475)


def test_mt_matches_feddersen_secant_form():
    # ΔK = Δσ·√(πa·sec(πa/W)) with Δσ = ΔP/(BW), a the half crack length.
    dsig, w, b = 48.28, 0.1524, 0.00254
    a = np.array([0.009, 0.02, 0.04, 0.06])
    expected = [dsig * math.sqrt(math.pi * x / math.cos(math.pi * x / w)) for x in a]
    g_sigma = make_geometry(config(MT, {"delta_sigma_mpa": dsig}))
    g_force = make_geometry(config(MT, {"delta_p_n": dsig * b * w * 1e6}))
    np.testing.assert_allclose(g_sigma.delta_k(a), expected, rtol=1e-12)
    np.testing.assert_allclose(g_force.delta_k(a), expected, rtol=1e-12)
    np.testing.assert_allclose(delta_k_middle_tension(a, dsig * b * w, b, w), expected, rtol=1e-12)
    assert g_sigma.upper_limit_m == pytest.approx(0.95 * w / 2) and g_sigma.lower_limit_m == 0.0


def test_plate_closed_form_and_limit():
    g = make_geometry(config(PLATE, {"delta_sigma_mpa": 100.0}))
    a = np.array([1e-4, 0.01, 0.5])
    np.testing.assert_allclose(g.delta_k(a), 100.0 * np.sqrt(np.pi * a), rtol=1e-14)
    np.testing.assert_allclose(delta_k_infinite_plate(a, 100.0), 100.0 * np.sqrt(np.pi * a), rtol=1e-14)
    assert g.upper_limit_m == 1.0


@pytest.mark.parametrize("geom,load", [(CT, {"delta_p_n": 5e3}), (MT, {"delta_sigma_mpa": 50.0}),
                                       (PLATE, {"delta_sigma_mpa": 80.0})])
def test_beyond_validity_is_inf_never_nan(geom, load):
    g = make_geometry(config(geom, load))
    u = g.upper_limit_m
    a = np.array([0.5 * u, 0.999999 * u, u, 1.01 * u, 10 * u, np.inf])
    dk = g.delta_k(a)
    assert not np.isnan(dk).any()
    assert np.isfinite(dk[:2]).all() and np.isposinf(dk[2:]).all()
    # the clipped log form used by the integrators stays finite at and above the limit
    lk = g.log_delta_k_clipped(a)
    assert np.isfinite(lk).all()
    np.testing.assert_allclose(lk[:2], np.log(dk[:2]), rtol=1e-12)
    np.testing.assert_allclose(lk[2:], math.log(float(g.delta_k_formula(u))), rtol=1e-12)
    np.testing.assert_allclose(g.log_delta_k_from_log_a(np.log(a[:2])), np.log(dk[:2]), rtol=1e-12)


def test_outside_validity_flag():
    g = make_geometry(config(CT, {"delta_p_n": 5e3}))
    flags = g.outside_validity(np.array([0.005, 0.0099, 0.01, 0.03]))
    assert flags.tolist() == [True, True, False, False]
    # below the lower limit the formula is still used as it is
    assert float(g.delta_k(0.005)) == pytest.approx(5e-3 / (0.0125 * math.sqrt(0.05)) * ct_factor_by_hand(0.1))
    plate = make_geometry(config(PLATE, {"delta_sigma_mpa": 80.0}))
    assert not plate.outside_validity(np.array([1e-6, 0.3])).any()


def test_critical_crack_plate_closed_form():
    k_ic, r, dsig = 30.0, 0.1, 100.0
    cfg = config(PLATE, {"delta_sigma_mpa": dsig}, critical_crack_m=None,
                 fracture_toughness_mpa_sqrt_m=k_ic, stress_ratio=r)
    expected = (k_ic * (1 - r) / dsig) ** 2 / math.pi
    assert critical_crack_length(cfg, make_geometry(cfg)) == pytest.approx(expected, rel=1e-10)


def test_critical_crack_ct_solves_kmax_equals_kic():
    cfg = config(CT, {"delta_p_n": 5000.0}, critical_crack_m=None, fracture_toughness_mpa_sqrt_m=40.0, stress_ratio=0.1)
    g = make_geometry(cfg)
    a_c = critical_crack_length(cfg, g)
    alpha = a_c / 0.05
    k_max = 5e-3 / (0.0125 * math.sqrt(0.05)) * ct_factor_by_hand(alpha) / 0.9
    assert k_max == pytest.approx(40.0, rel=1e-9)
    assert g.lower_limit_m < a_c < g.upper_limit_m


def test_critical_crack_given_is_capped_at_limit():
    cfg = config(CT, {"delta_p_n": 5e3}, critical_crack_m=0.049)
    assert critical_crack_length(cfg, make_geometry(cfg)) == pytest.approx(0.0475)
    cfg = config(CT, {"delta_p_n": 5e3}, critical_crack_m=0.03)
    assert critical_crack_length(cfg, make_geometry(cfg)) == 0.03


def test_critical_crack_never_reached_is_limit_and_too_high_load_raises():
    cfg = config(PLATE, {"delta_sigma_mpa": 1.0}, critical_crack_m=None, fracture_toughness_mpa_sqrt_m=100.0)
    assert critical_crack_length(cfg, make_geometry(cfg)) == 1.0
    too_high = {"geometry": CT, "load": {"delta_p_n": 1e7}, "prior": PRIOR, "measurement_noise_m": 1e-4,
                "fracture_toughness_mpa_sqrt_m": 10.0}
    with pytest.raises(ValidationError, match="too high") as refused:  # a new configuration: at its field
        ModelConfig.model_validate(too_high)
    assert [e["loc"] for e in refused.value.errors()] == [("fracture_toughness_mpa_sqrt_m",)]
    cfg = ModelConfig.model_validate(too_high, context=STORED)  # read back as stored, the engine refuses it
    with pytest.raises(ValueError, match="too high"):
        critical_crack_length(cfg, make_geometry(cfg))
