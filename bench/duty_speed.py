"""Speed of the hitting time under a future duty (SPEC §7.4) against the constant-load quadrature (§4.3).

N = 10,000 particles drawn from the An–Choi–Kim prior; a 3-block duty spanning their lives (80 %
of the creation load for 0.3 × the median constant-load RUL, 120 % for 0.2 × it, then the
creation load until failure), so the particles fail in all three blocks.  Times are the
median wall-clock ``perf_counter`` of REPEATS calls, taken in turns so a slower phase of a shared
machine falls on both alike.  The target is at most 2 × the quadrature.  A second line shows the
same duty on a model with a fracture toughness, where each load has its own critical crack (each
further one costs the cycles between it and the first, over the particles still alive), and both
lines show a duty of MAX_DUTY_BLOCKS blocks alternating two loads over twice the median life (the
longest duty allowed).  Run: ``python -m bench.duty_speed``.
"""

from __future__ import annotations

from functools import partial

import numpy as np

from app.estimation.config import ModelConfig
from app.estimation.duty import MAX_DUTY_BLOCKS, Duty, DutyBlock
from app.estimation.duty_rul import hitting_cycles_under_duty
from app.estimation.paris import ParisModel
from app.estimation.rul import hitting_cycles_quadrature
from bench.common import DELTA_SIGMA, plate_model, timed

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


def main() -> None:
    print(f"hitting times at N = {N_PARTICLES:,}, median of {REPEATS} calls (target: 3-block duty ≤ 2 × quadrature)")
    for name, (q, d, long) in measure().items():
        print(f"  {name:<20} quadrature {q:7.2f} ms   3-block duty {d:7.2f} ms (× {d / q:4.2f})   "
              f"{MAX_DUTY_BLOCKS:,}-block duty {long:7.2f} ms (× {long / q:4.2f})")


if __name__ == "__main__":
    main()
