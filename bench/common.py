"""Shared pieces of the benchmarks: the An–Choi–Kim problem, timing statistics, the machine.

The synthetic problem is the one of ``tests/estimation/test_calibration.py`` (An, Choi & Kim
2013): an infinite plate under Δσ = 75 MPa, true m = 3.8 and C = 1.5e-10, a0 = 10 mm, failure at
50 mm, priors m ~ N(4.0, 0.2) and ln C ~ N(−23, 1.1).  True paths are drawn with the engine's own
transition (increment noise included), so every method faces the same data for a given seed.
"""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.estimation.config import ModelConfig
from app.estimation.defaults import new_component_estimator
from app.estimation.estimator_config import EstimatorConfig
from app.estimation.paris import ParisModel

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO / ".." / "shared" / "data"
DOCS = REPO / "docs"
#: Where the report and its figures go: docs/ for a full run, bench/out/ for a quick one.
OUTPUT = {"dir": DOCS}
METHODS = ("pf", "pf_mh", "pf_upi", "coupling_aware", "resample_move")

TRUE_LOG10_C, TRUE_M, A0, A_CRIT, DELTA_SIGMA = math.log10(1.5e-10), 3.8, 0.01, 0.05, 75.0


def plate_model(sigma_v: float = 0.001) -> dict:
    """The An–Choi–Kim component model (infinite plate, independent priors)."""
    return {
        "geometry": {"type": "infinite_plate"}, "load": {"delta_sigma_mpa": DELTA_SIGMA},
        "critical_crack_m": A_CRIT, "measurement_noise_m": sigma_v,
        "prior": {"crack_m": {"mean": A0, "sd": 0.0},
                  "log10_c": {"mean": -23 / math.log(10), "sd": 1.1 / math.log(10)},
                  "m": {"mean": 4.0, "sd": 0.2}},
    }


def new_component(model: dict, estimator: dict) -> dict:
    """``estimator`` as the service stores it for a new component with ``model``: its creation defaults
    written in (:func:`~app.estimation.defaults.new_component_estimator`), so a bench measures what a
    user gets from ``POST /v1/assets``, not the engine's bare defaults."""
    cfg = new_component_estimator(EstimatorConfig.model_validate(estimator), ModelConfig.model_validate(model))
    return cfg.model_dump(mode="json", exclude_unset=True)


@dataclass(frozen=True)
class CrackPath:
    """One simulated crack history: measurement times, true and measured cracks, true end of life."""

    cycles: np.ndarray
    truth: np.ndarray
    measured: np.ndarray
    eol: float

    def true_crack_at(self, c: float) -> float:
        return float(np.interp(c, self.cycles, self.truth))


def simulate_path(seed: int, sigma_v: float = 0.001, step: float = 100.0, stop: float = math.inf,
                  shift_at: float = math.inf, shift: float = 0.0) -> CrackPath:
    """Draw a true path with the engine's transition; the crossing of a_crit is interpolated.

    ``shift`` is a log-rate jump (the coupling disturbance) from ``shift_at`` cycles on.
    """
    model = ParisModel(ModelConfig.model_validate(plate_model(sigma_v)))
    rng = np.random.default_rng(1000 + seed)
    a, t, cs, tr, ys = np.array([A0]), 0.0, [], [], []
    while True:
        u = shift if t >= shift_at else 0.0
        a_new, _ = model.transition(a, TRUE_LOG10_C, TRUE_M, u, step, rng)
        if a_new[0] >= A_CRIT:
            eol = t + step * (A_CRIT - a[0]) / (a_new[0] - a[0])
            return CrackPath(np.array(cs), np.array(tr), np.array(ys), eol)
        a, t = a_new, t + step
        if t <= stop:
            cs.append(t), tr.append(a[0]), ys.append(a[0] + sigma_v * rng.standard_normal())


def timed(fn: Callable[[], object]) -> float:
    """Wall time of one call in seconds (perf_counter)."""
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def ms_stats(seconds: list[float]) -> dict[str, float]:
    """Median and 90th percentile in milliseconds, and the count."""
    x = np.asarray(seconds) * 1e3
    return {"median": float(np.median(x)), "p90": float(np.percentile(x, 90)),
            "p99": float(np.percentile(x, 99)), "n": int(x.size)}


def machine_info() -> dict[str, str]:
    """nproc, CPU model, memory, Python and numpy versions: the header of the report."""
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = "unknown"
    try:
        kb = int(Path("/proc/meminfo").read_text().split("MemTotal:")[1].split()[0])
        mem = f"{kb / 2**20:.1f} GiB"
    except (OSError, IndexError, ValueError):
        pass
    try:
        load = " / ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        load = "unknown"
    return {"nproc": str(os.cpu_count()), "cpu": cpu, "memory": mem, "python": platform.python_version(),
            "numpy": np.__version__, "platform": platform.platform(), "load_at_start": load}


def normals_probe() -> float:
    """µs to draw 20,000 standard normals (best of 5 × 100): how fast the machine is right now.

    The shared virtual machine has slower phases; printing this next to a timing lets a reader
    tell a slower phase from slower code.
    """
    import timeit

    rng = np.random.default_rng(0)
    return 1e6 * min(timeit.repeat(lambda: rng.standard_normal(20_000), number=100, repeat=5)) / 100


def fmt(x: float | None, digits: int = 3) -> str:
    """A compact number for tables; '–' for None/NaN."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, (int, np.integer)):
        return str(x)
    ax = abs(x)
    if ax != 0 and (ax >= 1e5 or ax < 1e-3):
        return f"{x:.{digits - 1}e}"
    return f"{x:.{digits}g}" if ax < 1000 else f"{x:.0f}"


def table(header: list[str], rows: list[list]) -> str:
    """A Markdown table (cells formatted with :func:`fmt` unless already strings)."""
    cells = [[c if isinstance(c, str) else fmt(c) for c in r] for r in rows]
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in cells]
    return "\n".join(out)


@dataclass
class Section:
    """One part of the report: a Markdown body (tables, figure links) and its summary lines."""

    title: str
    body: str
    summary: list[str]
    seconds: float = 0.0
    headline: list[str] | None = None


def savefig(fig, name: str) -> str:
    """Write a matplotlib figure to <output>/img/<name> and return its Markdown link."""
    img = OUTPUT["dir"] / "img"
    img.mkdir(parents=True, exist_ok=True)
    fig.savefig(img / name, dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return f"![{name}](img/{name})"


def pyplot():
    """matplotlib.pyplot with the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.rcParams.update({"font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9})
    return plt


def guarded_update(est, cycles: float, value: float, tally: list[int]) -> None:
    """``est.update`` under the component's default guard, counting in ``tally`` = [refused, readings].

    A refused reading is counted and then applied with ``force``, so the rest of the run is what
    it would be without the guard (docs/estimation.md "Bad readings": the guard must refuse no
    genuine reading).
    """
    from app.estimation.guard import ReadingRefused

    tally[1] += 1
    try:
        est.update(cycles, value)
    except ReadingRefused:
        tally[0] += 1
        est.update(cycles, value, force=True)


def log_rate_shift(t0: float, t1: float, step_at: float, ratio: float, m: float = TRUE_M) -> float:
    """ln φ over [t0, t1] for the load ``ratio`` from ``step_at`` on: φ = (n_before + n_after·ρ^m)/(t1 − t0)."""
    if ratio == 1.0 or t1 <= step_at:
        return 0.0
    before = min(max(step_at - t0, 0.0), t1 - t0)
    return math.log((before + (t1 - t0 - before) * ratio ** m) / (t1 - t0))


def stepped_path(model, rng, gap: float, step_at: float, ratio: float, sigma_v: float
                 ) -> tuple[list[float], list[float], list[float], float]:
    """A true An–Choi–Kim path read every ``gap`` cycles whose load steps by ``ratio`` at ``step_at``:
    (cycles, true cracks, readings, end of life with the crossing of A_CRIT interpolated in its gap).

    One transition draw and one measurement draw per gap, whatever the step, so one ``rng`` seed gives
    the same readings before the step for every ratio (on the plate a load step by ρ is the log-rate
    shift m·ln ρ, :func:`log_rate_shift`).
    """
    a, t, cs, tr, ys = np.array([A0]), 0.0, [], [], []
    while True:
        u = log_rate_shift(t, t + gap, step_at, ratio)
        a_new, _ = model.transition(a, TRUE_LOG10_C, TRUE_M, u, gap, rng)
        if a_new[0] >= A_CRIT:
            return cs, tr, ys, t + gap * (A_CRIT - a[0]) / (a_new[0] - a[0])
        a, t = a_new, t + gap
        cs.append(t), tr.append(float(a[0])), ys.append(float(a[0] + sigma_v * rng.standard_normal()))
