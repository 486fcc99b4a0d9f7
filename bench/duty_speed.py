"""Speed of the hitting time under a future duty (SPEC §7.4) against the constant-load quadrature (§4.3).

N = 10,000 particles drawn from the An–Choi–Kim prior; a 3-block duty spanning their lives (80 %
of the creation load for 0.3 × the median constant-load RUL, 120 % for 0.2 × it, then the
creation load until failure), so the particles fail in all three blocks.  Times are the
median wall-clock ``perf_counter`` of REPEATS calls, taken in turns so a slower phase of a shared
machine falls on both alike.  The target is at most 2 × the quadrature.  A second line shows the
same duty on a model with a fracture toughness, where each load has its own critical crack (each
further one costs the cycles between it and the first, over the particles still alive), and both
lines show a duty of MAX_DUTY_BLOCKS blocks alternating two loads over twice the median life (the
longest duty allowed).

The service's two paths follow (:func:`measure_estimator`): ``Estimator.rul`` (what ``GET /rul``
computes for one component, its summary included) against the same call under that 3-block duty
(what ``POST /forecasts`` computes), target at most 2×; and one ``coupling_aware`` update at
N = 10,000 with no load record, with usage reports at the creation load (the same transition,
bit for bit) and with a load change inside every gap, target: no record at most 1.10 × the update
as it was.  The update "as it was" cannot run beside the new one, so the line reports what the
new code adds when there is no record, the check that the gap runs at the creation load, timed on
its own against the update.  Run: ``python -m bench.duty_speed``.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from app.estimation import Estimator
from app.estimation.config import ModelConfig
from app.estimation.duty import MAX_DUTY_BLOCKS, Duty, DutyBlock, reference_load
from app.estimation.paris import ParisModel
from app.estimation.rul.hitting import hitting_cycles_quadrature
from app.estimation.rul.under_duty import hitting_cycles_under_duty
from bench.common import DELTA_SIGMA, plate_model, table, timed

N_PARTICLES = 10_000
REPEATS = 30


def _duty(life: float) -> Duty:
    return Duty((DutyBlock(0.3 * life, load=0.8 * DELTA_SIGMA), DutyBlock(0.2 * life, load=1.2 * DELTA_SIGMA),
                 DutyBlock(None, load=DELTA_SIGMA)), "delta_sigma_mpa")


def _long_duty(life: float) -> Duty:
    """MAX_DUTY_BLOCKS blocks alternating 80 % and 120 % of the creation load over twice the median life."""
    n = MAX_DUTY_BLOCKS
    return Duty(tuple(DutyBlock(2.0 * life / n if i < n - 1 else None, load=(0.8 if i % 2 else 1.2) * DELTA_SIGMA)
                      for i in range(n)), "delta_sigma_mpa")


def _models() -> dict[str, ParisModel]:
    fixed = plate_model()
    tough = dict(fixed)
    del tough["critical_crack_m"]
    tough["fracture_toughness_mpa_sqrt_m"] = 60.0
    return {"critical_crack_m": ParisModel(ModelConfig.model_validate(fixed)),
            "fracture toughness": ParisModel(ModelConfig.model_validate(tough))}


def measure(n: int = N_PARTICLES, repeats: int = REPEATS) -> dict[str, tuple[float, float, float]]:
    """Median ms of (quadrature, 3-block duty, MAX_DUTY_BLOCKS-block duty) per failure criterion."""
    out = {}
    for name, model in _models().items():
        cloud = model.initial_particles(n, np.random.default_rng(0))
        args = (model, cloud["a"], cloud["log10_c"], cloud["m"], 0.0)
        life = float(np.median(hitting_cycles_quadrature(*args)))
        duty, long_duty = _duty(life), _long_duty(life)
        quad_s, duty_s, long_s = [], [], []
        for _ in range(repeats):
            quad_s.append(timed(partial(hitting_cycles_quadrature, *args)))
            duty_s.append(timed(partial(hitting_cycles_under_duty, *args, duty)))
            long_s.append(timed(partial(hitting_cycles_under_duty, *args, long_duty)))
        out[name] = tuple(1e3 * float(np.median(t)) for t in (quad_s, duty_s, long_s))
    return out


UPDATE_N = 10_000
UPDATE_STEPS = 12
#: records in the long history an update is timed with (a record every few cycles)
LONG_HISTORY = 5_000


def _updated_estimator(loads: list[tuple[float, float]], seed: int = 3) -> tuple[Estimator, list[tuple[float, float]]]:
    """A coupling_aware estimator at N = UPDATE_N with the load history ``loads``, and the readings to apply."""
    est = Estimator.create(plate_model(), {"method": "coupling_aware", "outliers": "accept"}, n_particles=UPDATE_N,
                           seed=seed)
    est.set_loads(loads)
    path = [(100.0 * (k + 1), 0.01 + 2e-4 * (k + 1)) for k in range(UPDATE_STEPS)]
    return est, path


def _update_ms(loads: list[tuple[float, float]]) -> float:
    est, path = _updated_estimator(loads)
    times = [timed(partial(est.update, c, y)) for c, y in path]
    return 1e3 * float(np.median(times[2:]))


def measure_estimator(repeats: int = 10) -> dict[str, float]:
    """Median ms of the service's paths at N = 10,000 (module docstring)."""
    est, path = _updated_estimator([])
    for c, y in path:
        est.update(c, y)
    life = float(est.rul()["rul_cycles"]["median"])
    ref = reference_load(est.model, "delta_sigma_mpa")
    duty = Duty((DutyBlock(0.3 * life, load=0.8 * ref), DutyBlock(0.2 * life, load=1.2 * ref),
                 DutyBlock(None, load=ref)), "delta_sigma_mpa")
    rul_s, forecast_s = [], []
    for _ in range(repeats):
        rul_s.append(timed(est.rul))
        forecast_s.append(timed(partial(est.rul, duty=duty)))
    check_s = [timed(partial(est.cloud.log_load_factor, est.cycles, est.cycles + 100.0)) for _ in range(200)]
    usage = [(50.0 + 100.0 * k, 1.0) for k in range(UPDATE_STEPS)]
    changing = [(50.0 + 100.0 * k, 1.2 if k % 2 else 0.9) for k in range(UPDATE_STEPS)]
    # a historian's history: LONG_HISTORY records over the readings, the load changing every 50th
    end = 100.0 * UPDATE_STEPS
    long = [(end * (k + 1) / (LONG_HISTORY + 1), 1.0 + 0.05 * ((k // 50) % 2)) for k in range(LONG_HISTORY)]
    return {"rul": 1e3 * float(np.median(rul_s)), "forecast": 1e3 * float(np.median(forecast_s)),
            "update": _update_ms([]), "update_usage": _update_ms(usage), "update_changing": _update_ms(changing),
            "update_long": _update_ms(long), "check": 1e3 * float(np.median(check_s))}


def report(quick: bool = False) -> tuple[str, list[str]]:
    """The speed part of the report's Changing duty section: a Markdown table and its summary lines."""
    repeats = 5 if quick else REPEATS
    hitting = measure(repeats=repeats)
    e = measure_estimator(repeats=3 if quick else 10)
    rows = [[f"hitting time, {name}", f"{q:.2f}", f"{d:.2f}", f"{d / q:.2f}", "≤ 2"]
            for name, (q, d, _) in hitting.items()]
    rows.append(["`Estimator.rul` (GET /rul against POST /forecasts)", f"{e['rul']:.2f}", f"{e['forecast']:.2f}",
                 f"{e['forecast'] / e['rul']:.2f}", "≤ 2"])
    text = "\n\n".join([
        f"**Speed** at N = {N_PARTICLES:,} (median ms; `bench/duty_speed.py`): the 3-block duty against the "
        "constant-load answer.",
        table(["what", "constant load", "3-block duty", "ratio", "target"], rows),
        f"One `coupling_aware` update at N = {UPDATE_N:,}: {e['update']:.2f} ms with no load record, "
        f"{e['update_usage']:.2f} ms with usage reports at the creation load (the same transition, bit for bit), "
        f"{e['update_changing']:.2f} ms with a load change inside every gap, {e['update_long']:.2f} ms with "
        f"{LONG_HISTORY:,} records in the history (a change every 50th; an interval bisects the history, "
        "and usage reports are not split points). What the load history adds to an "
        f"update without a record is the check that its gap runs at the creation load: {1e3 * e['check']:.1f} µs, "
        f"{100 * e['check'] / e['update']:.3f} % of the update (target ≤ 10 %)."])
    lines = [f"duty speed {name}: 3-block duty × {d / q:.2f} of the quadrature" for name, (q, d, _) in hitting.items()]
    lines.append(f"duty speed forecast × {e['forecast'] / e['rul']:.2f} of GET /rul's Estimator.rul; no-record check "
                 f"{100 * e['check'] / e['update']:.3f} % of an update")
    return text, lines


def main() -> None:
    print(f"hitting times at N = {N_PARTICLES:,}, median of {REPEATS} calls (target: 3-block duty ≤ 2 × quadrature)")
    for name, (q, d, long) in measure().items():
        print(f"  {name:<20} quadrature {q:7.2f} ms   3-block duty {d:7.2f} ms (× {d / q:4.2f})   "
              f"{MAX_DUTY_BLOCKS:,}-block duty {long:7.2f} ms (× {long / q:4.2f})")
    e = measure_estimator()
    print(f"Estimator.rul at N = {UPDATE_N:,}: default duty {e['rul']:7.2f} ms, "
          f"3-block forecast {e['forecast']:7.2f} ms (× {e['forecast'] / e['rul']:4.2f}; target ≤ 2)")
    print(f"coupling_aware update at N = {UPDATE_N:,}: no record {e['update']:7.2f} ms, usage reports at the creation "
          f"load {e['update_usage']:7.2f} ms, a load change in every gap {e['update_changing']:7.2f} ms, "
          f"{LONG_HISTORY:,} records in the history {e['update_long']:7.2f} ms; the "
          f"no-record check {1e3 * e['check']:6.1f} µs = {100 * e['check'] / e['update']:5.3f} % of the update "
          "(target ≤ 10 %)")


if __name__ == "__main__":
    main()
