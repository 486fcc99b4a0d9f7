"""Joint normal prior on (log10 C, m) (SPEC §3, §6): validation, sampling, estimators.

Statistical checks use fixed seeds and tolerances of K standard errors of the
sampling distribution of the statistic (K = 5 unless stated), so a correct
implementation fails with probability well below 1e-5 per check.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError
from scipy import stats

from app.estimation import Estimator
from app.estimation.bounds import MAX_PARIS_VARIANCE, STORED
from app.estimation.config import JointNormalPrior, ModelConfig, PriorConfig
from app.estimation.paris import PARAMETER_BOUNDS, ParisModel, joint_normal_in_bounds
from tests.factories import plate_crack, plate_model

pytestmark = pytest.mark.filterwarnings("error")

K = 5.0  # standard errors allowed in statistical checks
CRACK = {"mean": 0.01, "sd": 0.0}
MEAN = [-10.5, 3.5]
SD = (0.3, 0.2)
RHO = -0.99
COV = [[SD[0] ** 2, RHO * SD[0] * SD[1]], [RHO * SD[0] * SD[1], SD[1] ** 2]]
METHODS = ["pf", "pf_mh", "pf_upi", "coupling_aware", "resample_move"]


def _prior(**paris_or_independent) -> dict:
    return {"crack_m": CRACK, **paris_or_independent}


def _errors(body: dict) -> list[dict]:
    with pytest.raises(ValidationError) as info:
        PriorConfig.model_validate(body)
    return info.value.errors()


# ------------------------------------------------------------------ 1. configuration
def test_joint_prior_accepted_and_accessors():
    """A valid joint block is accepted; paris_mean/paris_cov return it, paris_free says both free."""
    p = PriorConfig.model_validate(_prior(paris={"mean": MEAN, "cov": COV}))
    assert p.log10_c is None and p.m is None
    assert p.paris_mean() == (-10.5, 3.5)
    assert p.paris_cov() == COV
    assert p.paris_free() == (True, True)


def test_independent_prior_accessors():
    """Independent normals: mean pair, a diagonal covariance of the squared sds; sd = 0 is fixed."""
    p = PriorConfig.model_validate(_prior(log10_c={"mean": -11.0, "sd": 0.25}, m={"mean": 3.0, "sd": 0.0}))
    assert p.paris is None
    assert p.paris_mean() == (-11.0, 3.0)
    assert p.paris_cov() == [[0.0625, 0.0], [0.0, 0.0]]
    assert p.paris_free() == (True, False)


@pytest.mark.parametrize(
    "cov, fragment",
    [
        ([[0.1, 0.02], [0.03, 0.1]], "symmetric"),            # asymmetric beyond 1e-9 relative
        ([[0.0, 0.0], [0.0, 0.1]], "positive definite"),       # zero variance
        ([[-0.1, 0.0], [0.0, 0.1]], "positive definite"),      # negative variance
        ([[0.1, 0.0], [0.0, -0.1]], "positive definite"),      # negative variance (second)
        ([[0.1, 0.2], [0.2, 0.1]], "positive definite"),       # positive variances, det < 0
        ([[0.04, 0.06], [0.06, 0.09]], "positive definite"),   # det = 0 exactly (ρ = 1)
    ],
)
def test_joint_prior_rejects_bad_covariance(cov, fragment):
    """Non-symmetric or non-positive-definite covariances are rejected at loc ('paris',)."""
    errs = _errors(_prior(paris={"mean": MEAN, "cov": cov}))
    assert len(errs) == 1
    assert errs[0]["loc"] == ("paris",)
    assert "cov" in errs[0]["msg"] and fragment in errs[0]["msg"]


@pytest.mark.parametrize("scale", [1e-200, 1e-150, 1.0, 1e150, 1e200])
def test_positive_definiteness_does_not_depend_on_the_scale(scale):
    """cov and scale·cov are judged alike, where s00·s11 alone would underflow to 0 or overflow to inf
    (variances beyond MAX_PARIS_VARIANCE only as a stored configuration is read back)."""
    context = STORED if scale > MAX_PARIS_VARIANCE / 4 else None

    def validate(cov: list[list[float]]) -> None:
        JointNormalPrior.model_validate({"mean": MEAN, "cov": cov}, context=context)

    validate([[scale, 0.5 * scale], [0.5 * scale, scale]])
    validate([[scale, 0.0], [0.0, 4 * scale]])
    with pytest.raises(ValidationError, match="positive definite"):
        validate([[scale, 2 * scale], [2 * scale, scale]])
    with pytest.raises(ValidationError, match="positive definite"):  # ρ = 1 exactly
        validate([[scale, scale], [scale, scale]])


@pytest.mark.parametrize("j", [0, 1])
def test_a_variance_beyond_its_bound_is_refused_at_its_cell(j):
    """A variance above MAX_PARIS_VARIANCE (an sd above 100) is refused at its own cell."""
    cov = [[1.0, 0.0], [0.0, 1.0]]
    cov[j][j] = 2 * MAX_PARIS_VARIANCE
    errs = _errors(_prior(paris={"mean": MEAN, "cov": cov}))
    assert [(e["loc"], e["type"]) for e in errs] == [(("paris", "cov", j, j), "less_than_equal")]


def test_symmetry_tolerance_is_relative_1e9():
    """Symmetry is judged with relative tolerance 1e-9: 1e-11 relative passes, 1e-7 does not."""
    off = 0.01
    JointNormalPrior.model_validate({"mean": MEAN, "cov": [[0.1, off], [off * (1 + 1e-11), 0.1]]})
    with pytest.raises(ValidationError, match="symmetric"):
        JointNormalPrior.model_validate({"mean": MEAN, "cov": [[0.1, off], [off * (1 + 1e-7), 0.1]]})


@pytest.mark.parametrize(
    "paris, loc",
    [
        ({"mean": [-11.0, float("nan")], "cov": COV}, ("paris", "mean", 1)),
        ({"mean": [float("inf"), 3.0], "cov": COV}, ("paris", "mean", 0)),
        ({"mean": MEAN, "cov": [[0.1, 0.0], [0.0, float("inf")]]}, ("paris", "cov", 1, 1)),
        ({"mean": MEAN, "cov": [[float("nan"), 0.0], [0.0, 0.1]]}, ("paris", "cov", 0, 0)),
        ({"mean": [-11.0, 3.0, 1.0], "cov": COV}, ("paris", "mean")),
        ({"mean": [-11.0], "cov": COV}, ("paris", "mean")),
        ({"mean": MEAN, "cov": [[0.1, 0.0, 0.0], [0.0, 0.1]]}, ("paris", "cov", 0)),
        ({"mean": MEAN, "cov": [[0.1, 0.0]]}, ("paris", "cov")),
        ({"mean": MEAN, "cov": [[0.1, 0.0], [0.0, 0.1], [0.0, 0.0]]}, ("paris", "cov")),
        ({"mean": MEAN}, ("paris", "cov")),
        ({"mean": MEAN, "cov": COV, "sd": 1.0}, ("paris", "sd")),
    ],
)
def test_joint_prior_rejects_non_finite_and_wrong_shapes(paris, loc):
    """NaN/inf entries, wrong lengths, missing or unknown keys: the error loc names the field."""
    errs = _errors(_prior(paris=paris))
    assert loc in [e["loc"] for e in errs], errs


def test_model_config_error_loc_includes_prior():
    """Inside a whole model the same error is located at ('prior', 'paris')."""
    body = plate_model(prior=_prior(paris={"mean": MEAN, "cov": [[0.1, 0.2], [0.2, 0.1]]}))
    with pytest.raises(ValidationError) as info:
        ModelConfig.model_validate(body)
    assert [e["loc"] for e in info.value.errors()] == [("prior", "paris")]


@pytest.mark.parametrize(
    "extra, fragment",
    [
        ({"paris": {"mean": MEAN, "cov": COV}, "m": {"mean": 3.0, "sd": 0.1}}, "not both"),
        ({"paris": {"mean": MEAN, "cov": COV}, "log10_c": {"mean": -11.0, "sd": 0.1},
          "m": {"mean": 3.0, "sd": 0.1}}, "not both"),
        ({}, "paris"),
        ({"m": {"mean": 3.0, "sd": 0.1}}, "log10_c and m"),
        ({"log10_c": {"mean": -11.0, "sd": 0.1}}, "log10_c and m"),
    ],
)
def test_prior_form_is_exactly_one(extra, fragment):
    """Either independent log10_c + m or a joint paris block: not both, not neither, not half."""
    errs = _errors(_prior(**extra))
    assert len(errs) == 1 and fragment in errs[0]["msg"]


@pytest.mark.parametrize("j, mean", [(0, [-25.0, 3.0]), (1, [-11.0, 10.5])])
def test_joint_mean_outside_support_is_refused_at_its_entry(j, mean):
    """A joint prior mean outside PARAMETER_BOUNDS is refused like an independent one, at the
    field the user gave (prior.paris.mean[j]), not the independent form's prior.log10_c.mean."""
    body = plate_model(prior=_prior(paris={"mean": mean, "cov": COV}))
    with pytest.raises(ValidationError) as info:
        ModelConfig.model_validate(body)
    assert [e["loc"] for e in info.value.errors()] == [("prior", "paris", "mean", j)]
    assert "outside the support" in info.value.errors()[0]["msg"]


@pytest.mark.parametrize("name, mean", [("log10_c", -25.0), ("m", 0.2)])
def test_independent_mean_outside_support_is_refused_at_its_field(name, mean):
    body = plate_model()
    body["prior"] = {**body["prior"], name: {"mean": mean, "sd": 0.1}}
    with pytest.raises(ValidationError) as info:
        ModelConfig.model_validate(body)
    assert [e["loc"] for e in info.value.errors()] == [("prior", name, "mean")]


def test_a_stored_mean_outside_support_is_still_refused_by_the_model():
    """Read back from storage (no bound checked), the engine itself refuses such a prior, naming the field."""
    for j, mean in enumerate(([-25.0, 3.0], [-11.0, 10.5])):
        body = plate_model(prior=_prior(paris={"mean": mean, "cov": COV}))
        with pytest.raises(ValueError) as info:
            ParisModel(ModelConfig.model_validate(body, context=STORED))
        assert f"prior.paris.mean[{j}]" in str(info.value) and "outside its support" in str(info.value)
        assert "prior.log10_c" not in str(info.value) and "prior.m.mean" not in str(info.value)


# ------------------------------------------------------------------ 2. sampling
def _cov_se(cov: np.ndarray, n: int) -> np.ndarray:
    """Standard errors of the sample covariance entries of a bivariate normal: √((σ_ii σ_jj + σ_ij²)/n)."""
    d = np.diag(cov)
    return np.sqrt((np.outer(d, d) + cov**2) / n)


def test_joint_draws_match_prior_moments_and_strong_correlation():
    """N = 200,000 draws far from the bounds: mean, covariance and ρ = −0.99 within K s.e."""
    n = 200_000
    lc, m = joint_normal_in_bounds(MEAN, COV, n, np.random.default_rng(1))
    x = np.column_stack((lc, m))
    cov = np.array(COV)
    np.testing.assert_array_less(np.abs(x.mean(axis=0) - MEAN), K * np.sqrt(np.diag(cov) / n))
    np.testing.assert_array_less(np.abs(np.cov(x.T) - cov), K * _cov_se(cov, n))
    # s.e. of a sample correlation of a bivariate normal: (1 − ρ²)/√n
    r = np.corrcoef(x.T)[0, 1]
    assert abs(r - RHO) < K * (1 - RHO**2) / math.sqrt(n)


def test_joint_draws_follow_the_documented_cholesky_construction():
    """Far from the bounds nothing is redrawn: θ = μ + Z·Lᵀ with Z = one standard_normal((n, 2)) call."""
    n = 1000
    lc, m = joint_normal_in_bounds(MEAN, COV, n, np.random.default_rng(7))
    z = np.random.default_rng(7).standard_normal((n, 2))
    low = np.linalg.cholesky(np.array(COV))
    expected = np.array(MEAN) + z @ low.T
    np.testing.assert_allclose(lc, expected[:, 0], rtol=1e-13)
    np.testing.assert_allclose(m, expected[:, 1], rtol=1e-13)


def test_truncation_near_a_bound_matches_truncated_normal_theory():
    """m's mean 1 sd above its lower bound 0.5, log10 C far from its bounds, ρ = −0.9.

    Truncating the bivariate normal to m ≥ 0.5 makes m's marginal a truncated
    normal (scipy.stats.truncnorm with a = −1); log10 C | m stays normal with
    mean μ_c + ρσ_c/σ_m·(m − μ_m), so E[log10 C] and Var[log10 C] follow too.
    Clipping instead of truncation would pile 16% of the mass at m = 0.5.
    """
    n, rho, s_c, s_m, mu_c, mu_m = 200_000, -0.9, 0.3, 0.1, -11.0, 0.6
    cov = [[s_c**2, rho * s_c * s_m], [rho * s_c * s_m, s_m**2]]
    lc, m = joint_normal_in_bounds([mu_c, mu_m], cov, n, np.random.default_rng(3))
    lo, hi = PARAMETER_BOUNDS["m"]
    assert m.min() >= lo and m.max() <= hi
    assert np.mean(m == lo) == 0.0  # nothing clipped onto the bound
    tn = stats.truncnorm((lo - mu_m) / s_m, (hi - mu_m) / s_m, loc=mu_m, scale=s_m)
    p_below = tn.cdf(mu_m)  # share of m below its prior mean: (Φ(0) − Φ(−1))/(1 − Φ(−1)) ≈ 0.406
    assert abs(np.mean(m < mu_m) - p_below) < K * math.sqrt(p_below * (1 - p_below) / n)
    assert abs(m.mean() - tn.mean()) < K * tn.std() / math.sqrt(n)
    beta = rho * s_c / s_m
    mean_c = mu_c + beta * (tn.mean() - mu_m)
    var_c = s_c**2 * (1 - rho**2) + beta**2 * tn.var()
    assert abs(lc.mean() - mean_c) < K * math.sqrt(var_c / n)
    # s.e. of a sample variance ≈ √(2/n)·var (the distribution of log10 C is close to normal here)
    assert abs(lc.var() - var_c) < K * math.sqrt(2.0 / n) * var_c * 1.2


def test_draws_stay_inside_bounds_when_the_mean_sits_on_a_bound():
    """Mean exactly at both lower bounds with wide spread: every draw is inside PARAMETER_BOUNDS."""
    lo_c, hi_c = PARAMETER_BOUNDS["log10_c"]
    lo_m, hi_m = PARAMETER_BOUNDS["m"]
    cov = [[4.0, -1.8], [-1.8, 1.0]]
    lc, m = joint_normal_in_bounds([lo_c, lo_m], cov, 50_000, np.random.default_rng(5))
    assert lc.min() >= lo_c and lc.max() <= hi_c
    assert m.min() >= lo_m and m.max() <= hi_m
    assert np.all(np.isfinite(lc)) and np.all(np.isfinite(m))


def test_joint_draws_are_reproducible_from_a_seed():
    """Same seed → bit-identical draws; another seed → different draws."""
    cov = [[0.09, -0.0594], [-0.0594, 0.04]]
    a = joint_normal_in_bounds([-11.0, 0.6], cov, 5000, np.random.default_rng(9))
    b = joint_normal_in_bounds([-11.0, 0.6], cov, 5000, np.random.default_rng(9))
    c = joint_normal_in_bounds([-11.0, 0.6], cov, 5000, np.random.default_rng(10))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def _model(prior: dict) -> ParisModel:
    return ParisModel(ModelConfig.model_validate(plate_model(prior=prior)))


def test_initial_particles_with_joint_prior_draw_crack_then_pair():
    """initial_particles: a first (truncnorm, a > 0), then the pair through the Cholesky factor."""
    crack = {"mean": 0.01, "sd": 0.001}
    mdl = _model({"crack_m": crack, "paris": {"mean": MEAN, "cov": COV}})
    n = 2000
    p = mdl.initial_particles(n, np.random.default_rng(21))
    ref = np.random.default_rng(21)
    a = stats.truncnorm.rvs((0.0 - 0.01) / 0.001, math.inf, loc=0.01, scale=0.001, size=n, random_state=ref)
    theta = np.array(MEAN) + ref.standard_normal((n, 2)) @ np.linalg.cholesky(np.array(COV)).T
    np.testing.assert_array_equal(p["a"], a)
    np.testing.assert_allclose(p["log10_c"], theta[:, 0], rtol=1e-13)
    np.testing.assert_allclose(p["m"], theta[:, 1], rtol=1e-13)


def test_initial_particles_joint_prior_moments():
    """Through the model: 200,000 particles carry the prior's mean and covariance (K s.e.)."""
    n = 200_000
    p = _model({"crack_m": CRACK, "paris": {"mean": MEAN, "cov": COV}}).initial_particles(n, np.random.default_rng(4))
    x = np.column_stack((p["log10_c"], p["m"]))
    cov = np.array(COV)
    np.testing.assert_array_less(np.abs(x.mean(axis=0) - MEAN), K * np.sqrt(np.diag(cov) / n))
    np.testing.assert_array_less(np.abs(np.cov(x.T) - cov), K * _cov_se(cov, n))
    assert np.all(p["a"] == 0.01)


def test_independent_prior_draws_exactly_scipy_truncnorm_in_documented_order():
    """Independent priors are unaffected by the joint path: a, log10_c, m, each scipy truncnorm on one stream."""
    prior = {"crack_m": {"mean": 0.01, "sd": 0.002}, "log10_c": {"mean": -11.0, "sd": 0.4},
             "m": {"mean": 0.8, "sd": 0.3}}  # m close to its lower bound: real truncation
    n = 3000
    rng = np.random.default_rng(17)
    p = _model(prior).initial_particles(n, rng)
    ref = np.random.default_rng(17)
    lo_c, hi_c = PARAMETER_BOUNDS["log10_c"]
    lo_m, hi_m = PARAMETER_BOUNDS["m"]
    a = stats.truncnorm.rvs((0 - 0.01) / 0.002, math.inf, loc=0.01, scale=0.002, size=n, random_state=ref)
    lc = stats.truncnorm.rvs((lo_c + 11.0) / 0.4, (hi_c + 11.0) / 0.4, loc=-11.0, scale=0.4, size=n,
                             random_state=ref)
    m = stats.truncnorm.rvs((lo_m - 0.8) / 0.3, (hi_m - 0.8) / 0.3, loc=0.8, scale=0.3, size=n, random_state=ref)
    np.testing.assert_array_equal(p["a"], a)
    np.testing.assert_array_equal(p["log10_c"], lc)
    np.testing.assert_array_equal(p["m"], m)
    # the model consumed exactly those draws: both streams continue identically
    assert rng.random() == ref.random()


def test_independent_prior_with_diagonal_joint_twin_has_same_moments():
    """A diagonal joint block and the equivalent independent normals describe the same prior."""
    n = 200_000
    joint = _model({"crack_m": CRACK, "paris": {"mean": MEAN, "cov": [[0.09, 0.0], [0.0, 0.04]]}})
    indep = _model({"crack_m": CRACK, "log10_c": {"mean": MEAN[0], "sd": 0.3}, "m": {"mean": MEAN[1], "sd": 0.2}})
    pj = joint.initial_particles(n, np.random.default_rng(2))
    pi = indep.initial_particles(n, np.random.default_rng(2))
    for key, sd in (("log10_c", 0.3), ("m", 0.2)):
        # difference of two independent sample means / variances
        assert abs(pj[key].mean() - pi[key].mean()) < K * sd * math.sqrt(2.0 / n)
        assert abs(pj[key].var() - pi[key].var()) < K * sd**2 * math.sqrt(4.0 / n)
    assert abs(np.corrcoef(pj["log10_c"], pj["m"])[0, 1]) < K / math.sqrt(n)


# ------------------------------------------------------------------ 3. estimators
JOINT_PLATE = plate_model(prior={
    "crack_m": {"mean": 0.01, "sd": 0.0},
    "paris": {"mean": [-23 / math.log(10), 4.0],
              "cov": [[0.2282, -0.9 * 0.4777 * 0.2], [-0.9 * 0.4777 * 0.2, 0.04]]},
})
#: the plate's closed-form Paris path (true C, m of tests.factories) with small deterministic offsets
PATH = [(100.0 * k, plate_crack(100.0 * k) + 2e-4 * (-1) ** k) for k in range(1, 10)]


@pytest.mark.parametrize("method", METHODS)
def test_every_method_runs_with_joint_prior_and_restores_bit_for_bit(method):
    """Estimator.create with a paris prior, a few updates, then a snapshot continues bit for bit."""
    est = Estimator.create(JOINT_PLATE, {"method": method}, n_particles=300, disturbance_scale=0.1, seed=13)
    prior_corr = np.corrcoef(est.cloud.log10_c, est.cloud.m)[0, 1]
    assert prior_corr < -0.8  # the cloud starts with the prior's correlation (ρ = −0.9, n = 300)
    for c, y in PATH[:5]:
        est.update(c, y)
    st = est.state()
    assert st["updates"] == 5 and math.isfinite(st["crack_m"]["mean"])
    copy = Estimator.from_bytes(est.to_bytes())
    assert copy.model_cfg.prior.paris == est.model_cfg.prior.paris
    assert copy.state() == est.state()
    for c, y in PATH[5:]:
        est.update(c, y)
        copy.update(c, y)
        assert copy.state() == est.state()
    assert copy.rul(mode="stochastic") == est.rul(mode="stochastic")
    for key in ("a", "log10_c", "m", "logw"):
        assert np.array_equal(getattr(copy.cloud, key), getattr(est.cloud, key))
    for key, arr in est.cloud.extras.items():
        assert np.array_equal(copy.cloud.extras[key], arr)


def test_resample_move_prior_precision_is_inverse_of_joint_covariance():
    """resample_move's prior precision (prec0 diagonal, prec01 off-diagonal) is inv(cov)."""
    est = Estimator.create(JOINT_PLATE, {"method": "resample_move"}, n_particles=20, seed=0)
    inv = np.linalg.inv(np.array(JOINT_PLATE["prior"]["paris"]["cov"]))
    np.testing.assert_allclose(est.method.prec0, [inv[0, 0], inv[1, 1]], rtol=1e-12)
    assert est.method.prec01 == pytest.approx(inv[0, 1], rel=1e-12)
    np.testing.assert_array_equal(est.method.mu0, JOINT_PLATE["prior"]["paris"]["mean"])


def test_resample_move_target_with_empty_statistics_is_the_joint_prior_density():
    """With no path statistics the MH target is the prior: differences equal scipy's log-pdf differences."""
    est = Estimator.create(JOINT_PLATE, {"method": "resample_move"}, n_particles=50, seed=0)
    meth = est.method
    est.cloud.extras["rm"] = np.zeros((50, 5))
    prior = JOINT_PLATE["prior"]["paris"]
    rng = np.random.default_rng(0)
    th = rng.multivariate_normal(prior["mean"], prior["cov"], size=(2, 50))
    got = meth._log_target(th[0, :, 0], th[0, :, 1]) - meth._log_target(th[1, :, 0], th[1, :, 1])
    mvn = stats.multivariate_normal(prior["mean"], prior["cov"])
    np.testing.assert_allclose(got, mvn.logpdf(th[0]) - mvn.logpdf(th[1]), rtol=1e-9, atol=1e-9)
