"""What a new fleet member copies from a stored fit, and the configuration it starts from (SPEC §6).

A fit answers with the population's (log10 C, m) mean and predictive covariance
and the fleet's noise levels.  A member created ``from_fleet`` copies the joint
prior, the model's noise levels and, for a method that has a disturbance
(``pf_upi``, ``coupling_aware``), the disturbance's scale and memory; a method
without one (``pf``, ``pf_mh``, ``resample_move``) takes the noise levels the fit
found without a disturbance, which carry the fleet's persistent variability in
the increment noise, and, when the fleet keeps a disturbance, the prior fitted for
such a member (``noise.without_disturbance.mean``/``cov``: the population refitted
without crediting any of the members' spread to a disturbance).  Both kinds get
the joint Liu–West kernel, which keeps the prior's correlation, and the fit's
model-form correction g(a) (``model.rate_correction``) when it has one.
"""

from __future__ import annotations

from typing import Any

from app.estimation.defaults import DISTURBANCE_METHODS


def component_defaults(fit: dict[str, Any], method: str | None = None) -> dict[str, Any]:
    """``{"prior": {"paris": ...}, "model": {...}, "estimator": {...}}`` a member copies from ``fit``.

    ``method`` None means the default method, ``coupling_aware``.
    """
    noise = fit["noise"]
    with_disturbance = method is None or method in DISTURBANCE_METHODS
    levels = noise if with_disturbance or "without_disturbance" not in noise else noise["without_disturbance"]
    estimator: dict[str, Any] = {"liu_west": "joint"}
    if with_disturbance:
        estimator |= {"disturbance_scale": noise["disturbance_scale"],
                      "disturbance_memory_cycles": noise["disturbance_memory_cycles"]}
    model: dict[str, Any] = {"measurement_noise_m": levels["measurement_noise_m"],
                             "process_noise": levels["process_noise"],
                             "reference_cycles": noise["reference_cycles"]}
    correction = fit.get("rate_correction")
    if correction is not None:  # the fleet's model-form correction g(a), for every method (SPEC §6)
        model["rate_correction"] = {k: correction[k] for k in ("knots_m", "values", "variable") if k in correction}
    # a fleet that keeps a disturbance has a prior of its own for a member without one (fit_fleet)
    prior = levels if not with_disturbance and levels.get("mean") is not None else fit
    return {
        "prior": {"paris": {"mean": [float(v) for v in prior["mean"]],
                            "cov": [[float(v) for v in row] for row in prior["cov"]]}},
        "model": model,
        "estimator": estimator,
    }


def member_configs(model: dict[str, Any], first_reading_m: float, defaults: dict[str, Any],
                   method: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """(model, estimator) of a member with nothing of its own but its geometry, load and failure
    criterion (``model``) and its first reading: the crack prior is N(first reading, σ_v²)."""
    out = {k: v for k, v in model.items() if k not in ("prior", "measurement_noise_m")}
    out |= defaults["model"]
    out["prior"] = {"crack_m": {"mean": float(first_reading_m), "sd": defaults["model"]["measurement_noise_m"]},
                    **defaults["prior"]}
    return out, {"method": method, **defaults["estimator"]}
