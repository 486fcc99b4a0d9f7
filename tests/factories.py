"""Small builders of request bodies for the tests."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
STEAM_TURBINE = REPO / "examples" / "steam_turbine.json"


def unit(uid: str, *, output: list[str] | None = None, input: list[str] | None = None,  # noqa: A002
         control: list[str] | None = None, precondition: list[str] | None = None,
         timing: list[float] | None = None, precision: list[float] | None = None,
         **extra: Any) -> dict[str, Any]:
    body: dict[str, Any] = {"id": uid, "name": f"unit {uid}", "output": output or [],
                            "input": input or [], "control": control or [],
                            "precondition": precondition or []}
    if timing is not None or precision is not None:
        body["variability"] = {"timing": timing or [1, 0, 0, 0], "precision": precision or [1, 0, 0, 0]}
    body.update(extra)
    return body


def chain_system(name: str = "chain", n: int = 3) -> dict[str, Any]:
    """u1 → u2 → … → un, each passing its output label to the next unit's input."""
    units = []
    for i in range(1, n + 1):
        units.append(unit(f"u{i}", input=[f"s{i - 1}"] if i > 1 else [], output=[f"s{i}"],
                          timing=[0.7, 0.2, 0.1, 0.0], precision=[0.6, 0.2, 0.1, 0.1]))
    return {"name": name, "units": units}


def steam_turbine() -> dict[str, Any]:
    return copy.deepcopy(json.loads(STEAM_TURBINE.read_text()))


# --- assets -------------------------------------------------------------------------------

ACK_DELTA_SIGMA = 75.0
ACK_TRUE_M = 3.8
ACK_TRUE_C = 1.5e-10
ACK_A0 = 0.01


def plate_model(**overrides: Any) -> dict[str, Any]:
    """The An, Choi & Kim (2013) infinite-plate crack example as a component model."""
    model: dict[str, Any] = {
        "geometry": {"type": "infinite_plate"},
        "load": {"delta_sigma_mpa": ACK_DELTA_SIGMA},
        "critical_crack_m": 0.05,
        "prior": {
            "crack_m": {"mean": ACK_A0, "sd": 0.0},
            "log10_c": {"mean": -23 / math.log(10), "sd": 1.1 / math.log(10)},
            "m": {"mean": 4.0, "sd": 0.2},
        },
        "measurement_noise_m": 0.001,
    }
    model.update(overrides)
    return model


def plate_crack(cycles: float, m: float = ACK_TRUE_M, c: float = ACK_TRUE_C, a0: float = ACK_A0) -> float:
    """Closed-form Paris-law crack length of the infinite plate: a(N) for m ≠ 2."""
    k = 1 - m / 2
    return (a0 ** k + k * c * (ACK_DELTA_SIGMA * math.sqrt(math.pi)) ** m * cycles) ** (1 / k)


def plate_measurements(n: int = 10, step: float = 100.0, component: str = "c1",
                       noise: list[float] | None = None) -> list[dict[str, Any]]:
    """Noisy-looking but deterministic readings every ``step`` cycles."""
    offsets = noise or [0.0004, -0.0003, 0.0002, -0.0001, 0.0003, -0.0004, 0.0001, 0.0, -0.0002, 0.0002]
    return [{"component": component, "cycles": step * (i + 1),
             "value": round(plate_crack(step * (i + 1)) + offsets[i % len(offsets)], 7)}
            for i in range(n)]


def asset_body(name: str = "rotor-1", *, n_particles: int = 400, method: str = "pf",
               components: list[str] | None = None, seed: int = 7, **extra: Any) -> dict[str, Any]:
    comps = [{"id": cid, "model": plate_model(),
              "estimator": {"method": method, "n_particles": n_particles}}
             for cid in (components or ["c1"])]
    return {"name": name, "seed": seed, "components": comps, **extra}


# --- fleets -------------------------------------------------------------------------------
#: A population of plate cracks: (log10 C, m) jointly normal, strongly negatively correlated
#: (as in real data, SPEC §3), around the An–Choi–Kim constants.
FLEET_MEAN = (math.log10(ACK_TRUE_C), ACK_TRUE_M)
FLEET_SD = (0.08, 0.04)
FLEET_RHO = -0.9
FLEET_NOISE_M = 0.0001


def fleet_cov() -> list[list[float]]:
    (s0, s1), r = FLEET_SD, FLEET_RHO
    return [[s0 * s0, r * s0 * s1], [r * s0 * s1, s1 * s1]]


def plate_cycles_to(a_end: float, m: float, c: float, a0: float = ACK_A0) -> float:
    """Cycles for the infinite-plate crack to grow from ``a0`` to ``a_end`` (closed form, m ≠ 2)."""
    k = 1 - m / 2
    return (a_end ** k - a0 ** k) / (k * c * (ACK_DELTA_SIGMA * math.sqrt(math.pi)) ** m)


def fleet_paths(n: int, seed: int, readings: int = 20, a_end: float = 0.04, noise_m: float = FLEET_NOISE_M,
                disturbance: tuple[float, float] | None = None
                ) -> list[tuple[tuple[float, float], list[tuple[float, float]]]]:
    """``n`` members drawn from the population: per member its true (log10 C, m) and
    ``readings`` noisy (cycles, crack) readings, evenly spaced over the cycles the Paris
    line takes to reach ``a_end``.

    ``disturbance`` = (τ, memory as a fraction of that span) adds an Ornstein–Uhlenbeck
    log-rate deviation of stationary sd τ, held constant over each of 20 exact AR(1)
    steps per reading interval, the crack growing in closed form over each step.
    """
    import numpy as np

    rng = np.random.default_rng(seed)
    thetas = rng.multivariate_normal(FLEET_MEAN, fleet_cov(), size=n)
    out = []
    for log10_c, m in thetas:
        c = 10.0 ** log10_c
        end = plate_cycles_to(a_end, m, c)
        cycles = [float(round(end * (i + 1) / readings)) for i in range(readings)]
        if disturbance is None:
            truth = [plate_crack(x, m=m, c=c) for x in cycles]
        else:
            truth = _disturbed_crack(cycles, m, c, disturbance[0], disturbance[1] * end, rng)
        values = [round(a + float(rng.normal(0.0, noise_m)), 8) for a in truth]
        out.append(((float(log10_c), float(m)), list(zip(cycles, values, strict=True))))
    return out


def _disturbed_crack(cycles: list[float], m: float, c: float, tau: float, memory: float, rng: Any,
                     substeps: int = 20) -> list[float]:
    """The plate crack at ``cycles`` with an OU log-rate deviation u (see :func:`fleet_paths`)."""
    k = 1 - m / 2
    rate = k * c * (ACK_DELTA_SIGMA * math.sqrt(math.pi)) ** m
    y, u, now, out = ACK_A0 ** k, tau * float(rng.standard_normal()), 0.0, []
    for target in cycles:
        dt = (target - now) / substeps
        phi = math.exp(-dt / memory)
        for _ in range(substeps):
            y += rate * math.exp(u) * dt
            u = phi * u + tau * math.sqrt(1 - phi * phi) * float(rng.standard_normal())
        now = target
        out.append(y ** (1 / k))
    return out


def paris_model_body(geometry: dict[str, Any], load: dict[str, Any], crack_mean: float, critical: float,
                     **extra: Any) -> dict[str, Any]:
    """A small component model for engine tests: fixed priors (crack ``crack_mean``, log10 C −11, m 3),
    σ_v 0.1 mm, and ``critical`` as the critical crack unless a fracture toughness is given."""
    body: dict[str, Any] = {
        "geometry": geometry, "load": load,
        "prior": {"crack_m": {"mean": crack_mean}, "log10_c": {"mean": -11.0}, "m": {"mean": 3.0}},
        "measurement_noise_m": 1e-4,
    }
    body.update(extra)
    if "fracture_toughness_mpa_sqrt_m" not in body:
        body.setdefault("critical_crack_m", critical)
    return body


# --- revisions of the steam turbine (SPEC §8.1) ----------------------------------------------
def without_tank_coupling() -> dict:
    """The turbine with the rotor → oil tank coupling (f4 → f11) gone."""
    d = copy.deepcopy(steam_turbine())
    d["couplings"] = [c for c in d["couplings"] if (c["source"], c["target"]) != ("f4", "f11")]
    return d


def electric_oil_pump() -> dict:
    """The shaft-driven main oil pump replaced by a motor-driven one: pumping no longer needs shaft speed."""
    d = copy.deepcopy(steam_turbine())
    pump = next(u for u in d["units"] if u["id"] == "f9")
    del pump["precondition"]
    d["couplings"] = [c for c in d["couplings"] if (c["source"], c["target"]) != ("f5", "f9")]
    return d



def without_tank() -> dict:
    """The turbine without its oil tank (f11): what it fed and what fed it rerouted."""
    revised = copy.deepcopy(steam_turbine())
    revised["units"] = [u for u in revised["units"] if u["id"] != "f11"]
    revised["couplings"] = [c for c in revised["couplings"] if "f11" not in (c["source"], c["target"])]
    for u in revised["units"]:
        if u["id"] == "f13":
            u["output"] = [o for o in u["output"] if o != "return oil"]
        if u["id"] == "f9":
            u["input"] = ["makeup oil"]
    return revised


def turbine_components() -> list[dict[str, Any]]:
    """Three coupling-aware plate components bound to steam-turbine units: the rotor (f4), the oil tank (f11,
    its own σ_u 0.2) and one with an explicit count (f1, 321 particles)."""
    return [
        {"id": "rotor", "unit_id": "f4", "model": plate_model(), "estimator": {"method": "coupling_aware"}},
        {"id": "tank", "unit_id": "f11", "model": plate_model(),
         "estimator": {"method": "coupling_aware", "disturbance_scale": 0.2}},
        {"id": "pinned", "unit_id": "f1", "model": plate_model(),
         "estimator": {"method": "coupling_aware", "n_particles": 321}},
    ]
