"""Readers of the real fatigue data in ``../shared/data`` and per-specimen Paris-law fits.

The data are read in place, never copied.  ``virkler()`` gives the 68 Virkler, Hillberry & Goel
(1979) panels (half crack length, m); ``lu_meeker()`` the 21 Alloy-A paths of Lu & Meeker (1993)
(converted from inches to metres).  ``paris_fit`` is the ASTM E647 secant method: da/dN from
successive readings, ΔK at the mean crack of each interval, then least squares of
log10(da/dN) on log10(ΔK) — the usual way a user derives Paris constants from such data.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.estimation.config import ModelConfig
from app.estimation.paris import ParisModel
from bench.common import SHARED_DATA

INCH = 0.0254
VIRKLER_CSV = SHARED_DATA / "virkler" / "virkler.csv"
LU_MEEKER_CSV = SHARED_DATA / "lu_meeker" / "lu_meeker_alloyA_nlme_Fatigue.csv"


@dataclass(frozen=True)
class Specimen:
    """One crack history: cycles and crack length (m) at each reading."""

    name: str
    cycles: np.ndarray
    crack_m: np.ndarray


def _read(path: Path, length_col: str, scale: float) -> list[Specimen]:
    if not path.is_file():
        raise FileNotFoundError(f"data file not found: {path.resolve()} "
                                "(expected ../shared/data next to the repository)")
    rows: dict[str, list[tuple[float, float]]] = {}
    with path.open(newline="") as fh:
        for r in csv.DictReader(fh):
            rows.setdefault(r["specimen"], []).append((float(r["cycles"]), float(r[length_col]) * scale))
    out = []
    for name, pts in rows.items():
        pts.sort()
        arr = np.array(pts)
        out.append(Specimen(name, arr[:, 0], arr[:, 1]))
    return sorted(out, key=lambda s: int(s.name))


def virkler(path: Path = VIRKLER_CSV) -> list[Specimen]:
    """The 68 Virkler panels, half crack length in metres (9.0 → 49.8 mm)."""
    return _read(path, "crack_length_mm", 1e-3)


def lu_meeker(path: Path = LU_MEEKER_CSV) -> list[Specimen]:
    """The 21 Lu–Meeker Alloy-A paths, crack length in metres (0.90 in at 0 cycles)."""
    return _read(path, "crack_length_in", INCH)


VIRKLER_MODEL = {
    "geometry": {"type": "mt", "width_m": 0.1524, "thickness_m": 0.00254},
    "load": {"delta_sigma_mpa": 48.28}, "stress_ratio": 0.2, "critical_crack_m": 0.0498,
}
# Lu–Meeker give no geometry or load: an infinite plate with a nominal Δσ = 100 MPa, whose value
# is absorbed into the fitted C (the fit and the filter use the same ΔK, so predictions do not
# depend on it).  Failure at 1.6 in as in Lu & Meeker (1993).
LU_MEEKER_MODEL = {
    "geometry": {"type": "infinite_plate"}, "load": {"delta_sigma_mpa": 100.0},
    "critical_crack_m": 1.6 * INCH,
}


def delta_k(model: dict, a: np.ndarray) -> np.ndarray:
    """ΔK(a) of the model's geometry, through the engine's own geometry code."""
    cfg = dict(model, measurement_noise_m=1e-4,
               prior={"crack_m": {"mean": 0.01}, "log10_c": {"mean": -10.0}, "m": {"mean": 3.0}})
    return ParisModel(ModelConfig.model_validate(cfg)).geometry.delta_k(np.asarray(a, dtype=float))


def paris_fit(spec: Specimen, model: dict) -> tuple[float, float]:
    """(log10 C, m) of one specimen by the secant method (ASTM E647)."""
    da, dn = np.diff(spec.crack_m), np.diff(spec.cycles)
    ok = (da > 0) & (dn > 0)
    a_mid = 0.5 * (spec.crack_m[1:] + spec.crack_m[:-1])[ok]
    x = np.log10(delta_k(model, a_mid))
    y = np.log10(da[ok] / dn[ok])
    m, log10_c = np.polyfit(x, y, 1)
    return float(log10_c), float(m)


def loo_priors(fits: list[tuple[float, float]]) -> list[dict]:
    """Leave-one-out priors: for specimen i, the mean and sd of the other specimens' fits.

    Independent normals on log10 C and m, as the engine's prior takes them (it has no
    correlation field; the two are strongly correlated in these data, ρ ≈ −0.99).
    """
    arr = np.asarray(fits)
    out = []
    for i in range(len(arr)):
        rest = np.delete(arr, i, axis=0)
        out.append({"log10_c": {"mean": float(rest[:, 0].mean()), "sd": float(rest[:, 0].std(ddof=1))},
                    "m": {"mean": float(rest[:, 1].mean()), "sd": float(rest[:, 1].std(ddof=1))}})
    return out


def crossing_cycles(spec: Specimen, level: float) -> float | None:
    """Cycles at which the path first reaches ``level`` (linear between readings); None if never."""
    idx = np.nonzero(spec.crack_m >= level)[0]
    if idx.size == 0:
        return None
    k = int(idx[0])
    if k == 0:
        return float(spec.cycles[0])
    a0, a1, c0, c1 = spec.crack_m[k - 1], spec.crack_m[k], spec.cycles[k - 1], spec.cycles[k]
    return float(c0 + (c1 - c0) * (level - a0) / (a1 - a0))
