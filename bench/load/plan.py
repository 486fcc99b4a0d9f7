"""What the load test sends: its assets (from the steam-turbine example) and their readings.

Every asset is ``load-NNN``, bound to the steam-turbine system that ``make run`` seeds, with two
compact-tension components: the rotor on unit f4 (steam energy conversion) and the coupling on
f5 (power transmission), both ``coupling_aware`` within a particle budget of 2,000 (the
allocation gives the rotor the larger share). Readings follow the noise-free Paris path of the
components' prior means, every 50 cycles, with a deterministic scatter of 0.1 mm / 1,000 (half
the stated measurement noise), so the default bad-reading guard passes them all; none is sent
past 80 % of the critical crack. Reading ``k`` of a component is at ``(k + 1) · 50`` cycles and
carries the client id ``<run>-<component>-<k>``, unique per asset across runs.
"""

from __future__ import annotations

import json
import random
from functools import lru_cache
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
SYSTEM_EXAMPLE = REPO / "examples" / "steam_turbine.json"
ASSET_PREFIX = "load-"
#: (component id, FRAM unit of the steam-turbine example)
COMPONENTS = (("rotor", "f4"), ("coupling", "f5"))
PARTICLE_BUDGET = 2000
DELTA_P_N = 8000.0
CRITICAL_CRACK_M = 0.035
STEP_CYCLES = 50.0
NOISE_M = 0.0001
#: No reading beyond this fraction of the critical crack (the asset is then only read).
STOP_FRACTION = 0.8
#: Seconds a user waits between tasks (uniform).
WAIT_S = (0.2, 1.0)
BATCH_READINGS = (5, 20)
NDJSON_LINES = (5, 10)
WS_MESSAGES = (5, 10)


def asset_name(i: int) -> str:
    return f"{ASSET_PREFIX}{i:03d}"


def component_model() -> dict[str, Any]:
    """The README's rotor model (CT specimen) at a lower load, so a run stays far from failure."""
    return {
        "geometry": {"type": "ct", "width_m": 0.05, "thickness_m": 0.0125},
        "load": {"delta_p_n": DELTA_P_N}, "stress_ratio": 0.1, "critical_crack_m": CRITICAL_CRACK_M,
        "prior": {"crack_m": {"mean": 0.0125, "sd": 0.0002},
                  "log10_c": {"mean": -11.3, "sd": 0.2}, "m": {"mean": 3.0, "sd": 0.1}},
        "measurement_noise_m": 0.0002,
    }


def asset_body(i: int, system_id: str) -> dict[str, Any]:
    return {
        "name": asset_name(i), "system_id": system_id, "particle_budget": PARTICLE_BUDGET, "seed": 1000 + i,
        "components": [{"id": cid, "unit_id": unit, "model": component_model(),
                        "estimator": {"method": "coupling_aware"}} for cid, unit in COMPONENTS],
    }


def system_definition() -> dict[str, Any]:
    return json.loads(SYSTEM_EXAMPLE.read_text(encoding="utf-8"))


class CrackPath:
    """The noise-free crack length every ``STEP_CYCLES`` cycles, extended on demand."""

    def __init__(self) -> None:
        from app.estimation.config import ModelConfig
        from app.estimation.paris import ParisModel

        cfg = component_model()
        self.model = ParisModel(ModelConfig.model_validate(cfg))
        self.mean_log10_c = cfg["prior"]["log10_c"]["mean"]
        self.mean_m = cfg["prior"]["m"]["mean"]
        self.cracks = [cfg["prior"]["crack_m"]["mean"]]
        self.limit = STOP_FRACTION * CRITICAL_CRACK_M

    def at(self, step: int) -> float | None:
        """The crack after ``step`` steps; None beyond the stop fraction of the critical crack."""
        while len(self.cracks) <= step:
            last = self.cracks[-1]
            if last >= self.limit:
                return None
            grown = self.model.deterministic_growth([last], self.mean_log10_c, self.mean_m, 0.0, STEP_CYCLES)
            self.cracks.append(float(grown[0]))
        crack = self.cracks[step]
        return None if crack >= self.limit else crack


@lru_cache(maxsize=1)
def crack_path() -> CrackPath:
    return CrackPath()


def reading(asset: str, component: str, k: int, run: str) -> dict[str, Any] | None:
    """Reading ``k`` of ``component`` of the asset named ``asset`` (None past the stop fraction)."""
    crack = crack_path().at(k + 1)
    if crack is None:
        return None
    scatter = random.Random(f"{asset}/{component}/{k}").gauss(0.0, NOISE_M)
    return {"component": component, "cycles": (k + 1) * STEP_CYCLES, "value": round(crack + scatter, 7),
            "id": f"{run}-{component}-{k}"}


def next_index(last_cycles: float | None) -> int:
    """The index of the reading after one stored at ``last_cycles`` (0 when there is none)."""
    if last_cycles is None:
        return 0
    return int(last_cycles // STEP_CYCLES)
