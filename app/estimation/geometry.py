"""Stress-intensity range of a cracked specimen (SPEC §3, ASTM E647 forms).

Fatigue crack growth is driven by the stress-intensity range ΔK, which depends
on the crack length ``a`` through a geometry factor.  Three geometries are
supported: the compact-tension specimen (``ct``), the middle-tension panel
(``mt``, ``a`` is the half crack length) and a centre crack in an infinite
plate.  Every formula is valid only on a range of ``α``: below the lower limit
it is still used as it is and the state is flagged ``outside_validity``; at or
above the upper limit the component counts as failed, so :meth:`Geometry.delta_k`
returns ``+inf`` there (never NaN).

Units: ``a``, ``W``, ``B`` in metres, ΔP in MN (the API gives newtons, divided by
10⁶ here), Δσ in MPa, so ΔK comes out in MPa·√m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from app.estimation.arrays import Array

#: The specimen geometries (SPEC §3).
GeometryType = Literal["ct", "mt", "infinite_plate"]


class GeometrySpec(Protocol):
    """What a geometry is built from: a model's ``geometry`` block (``GeometryConfig``)."""

    @property
    def type(self) -> GeometryType: ...
    @property
    def width_m(self) -> float | None: ...
    @property
    def thickness_m(self) -> float | None: ...


class LoadSpec(Protocol):
    """A model's ``load`` block (``LoadConfig``)."""

    @property
    def delta_sigma_mpa(self) -> float | None: ...
    @property
    def delta_p_n(self) -> float | None: ...


class ModelSpec(Protocol):
    """The parts of a model configuration (``ModelConfig``) a geometry and its failure crack read.

    A protocol rather than the configuration's class, so this module stands below the
    configuration, which checks a new model against its geometry.
    """

    @property
    def geometry(self) -> GeometrySpec: ...
    @property
    def load(self) -> LoadSpec: ...
    @property
    def critical_crack_m(self) -> float | None: ...
    @property
    def fracture_toughness_mpa_sqrt_m(self) -> float | None: ...
    @property
    def stress_ratio(self) -> float: ...

#: Upper validity limit of α for ``ct`` and ``mt`` (ASTM E647).
ALPHA_UPPER = 0.95
#: Lower validity limit of α for ``ct`` (ASTM E647).
CT_ALPHA_LOWER = 0.2
#: Crack length treated as the upper limit of an infinite plate (SPEC §3).
PLATE_UPPER_LIMIT_M = 1.0
#: Newtons per meganewton: the API gives ΔP in N, the formulas want MN.
N_PER_MN = 1.0e6


def compact_tension_factor(alpha: ArrayLike) -> Array:
    """Dimensionless E647 CT factor f(α) = (2+α)/(1−α)^{3/2}·(0.886 + 4.64α − 13.32α² + 14.72α³ − 5.6α⁴)."""
    x = np.asarray(alpha, dtype=float)
    poly = 0.886 + x * (4.64 + x * (-13.32 + x * (14.72 + x * -5.6)))
    one_minus = 1.0 - x
    return (2.0 + x) * poly / (one_minus * np.sqrt(one_minus))


def delta_k_compact_tension(
    a: ArrayLike, delta_p_mn: float, thickness_m: float, width_m: float
) -> Array:
    """ASTM E647 compact tension: ΔK = ΔP/(B√W)·f(α), α = a/W (SPEC §3). No limit handling."""
    return delta_p_mn / (thickness_m * math.sqrt(width_m)) * compact_tension_factor(
        np.asarray(a, dtype=float) / width_m
    )


def delta_k_middle_tension(
    a: ArrayLike, delta_p_mn: float, thickness_m: float, width_m: float
) -> Array:
    """ASTM E647 middle tension: ΔK = ΔP/B·√(πα/(2W)·sec(πα/2)), α = 2a/W (SPEC §3).

    ``a`` is the half crack length.  No limit handling.
    """
    alpha = 2.0 * np.asarray(a, dtype=float) / width_m
    half_pi_alpha = 0.5 * math.pi * alpha
    return delta_p_mn / thickness_m * np.sqrt(half_pi_alpha / width_m / np.cos(half_pi_alpha))


def delta_k_infinite_plate(a: ArrayLike, delta_sigma_mpa: float) -> Array:
    """Centre crack in an infinite plate: ΔK = Δσ·√(πa) (SPEC §3)."""
    return delta_sigma_mpa * np.sqrt(math.pi * np.asarray(a, dtype=float))


@dataclass(frozen=True)
class Geometry:
    """A specimen geometry with its load, validity limits and ΔK (SPEC §3).

    Build it with :func:`make_geometry`.  ``delta_p_mn`` is the force range in
    MN (``ct``/``mt``); ``delta_sigma_mpa`` the stress range (infinite plate).
    """

    kind: GeometryType
    upper_limit_m: float
    lower_limit_m: float
    width_m: float | None = None
    thickness_m: float | None = None
    delta_p_mn: float | None = None
    delta_sigma_mpa: float | None = None

    @property
    def _width(self) -> float:
        """W of a ``ct`` or ``mt`` specimen."""
        if self.width_m is None:
            raise ValueError(f"geometry {self.kind!r} has no width_m")
        return self.width_m

    @property
    def _specimen(self) -> tuple[float, float, float]:
        """(ΔP in MN, B, W) of a ``ct`` or ``mt`` specimen."""
        if self.delta_p_mn is None or self.thickness_m is None:
            raise ValueError(f"geometry {self.kind!r} has no delta_p_mn or thickness_m")
        return self.delta_p_mn, self.thickness_m, self._width

    @property
    def _delta_sigma(self) -> float:
        """Δσ of the infinite plate."""
        if self.delta_sigma_mpa is None:
            raise ValueError(f"geometry {self.kind!r} has no delta_sigma_mpa")
        return self.delta_sigma_mpa

    def delta_k_formula(self, a: ArrayLike) -> Array:
        """ΔK from the raw formula, with ``a`` clipped into [0, upper_limit_m] (always finite)."""
        x = np.clip(np.asarray(a, dtype=float), 0.0, self.upper_limit_m)
        if self.kind == "ct":
            return delta_k_compact_tension(x, *self._specimen)
        if self.kind == "mt":
            return delta_k_middle_tension(x, *self._specimen)
        return delta_k_infinite_plate(x, self._delta_sigma)

    def delta_k(self, a: ArrayLike) -> Array:
        """ΔK in MPa·√m; ``+inf`` at or above the upper validity limit (failed), never NaN."""
        a = np.asarray(a, dtype=float)
        return np.where(a >= self.upper_limit_m, np.inf, self.delta_k_formula(a))

    def log_delta_k_clipped(self, a: ArrayLike) -> Array:
        """ln ΔK(min(a, upper_limit_m)) for a > 0: finite, used by the growth integrators.

        The integrators cap the crack at the limit themselves, so they need a
        finite rate there.  Same formulas as the named functions, rearranged
        in place and in log form because this is the hot path of the filter.
        """
        x = np.minimum(a, self.upper_limit_m)
        if self.kind == "infinite_plate":
            with np.errstate(divide="ignore"):
                np.log(x, out=x)
            x *= 0.5
            x += self._log_k0
            return x
        if self.kind == "mt":  # ln(ΔP/(BW)) + ½ln π + ½ln(a / cos(πa/W))
            c = x * (math.pi / self._width)
            np.cos(c, out=c)
            x /= c
            with np.errstate(divide="ignore"):
                np.log(x, out=x)
            x *= 0.5
            x += self._log_k0
            return x
        x *= 1.0 / self._width  # ct: α
        p = _compact_tension_factor_inplace(x, divide_by_sqrt_alpha=False)
        np.log(p, out=p)
        p += self._log_k0
        return p

    def log_delta_k_from_log_a(self, log_a: Array) -> Array:
        """ln ΔK as a function of ln a (clipped at the limit); cheap for the plate."""
        if self.kind == "infinite_plate":
            out = np.minimum(log_a, math.log(self.upper_limit_m))
            out *= 0.5
            out += self._log_k0
            return out
        return self.log_delta_k_clipped(np.exp(log_a))

    @property
    def has_shape_factor(self) -> bool:
        """False for the plate, whose ΔK = K0·√a exactly (F ≡ 1)."""
        return self.kind != "infinite_plate"

    @property
    def log_k0_power_law(self) -> float:
        """ln K0 of the power-law form ΔK = K0·√a·F(a) used by the integrators.

        Plate: Δσ√π; ``mt``: ΔP√π/(BW); ``ct``: ΔP/(BW) (then F = f(α)/√α).
        """
        if self.kind == "ct":
            delta_p, thickness, width = self._specimen
            return math.log(delta_p / (thickness * width))
        return self._log_k0

    def log_shape_factor(self, a: Array) -> Array:
        """ln F(a) = ln ΔK − ln K0 − ½ln a, ``a`` clipped into (0, upper limit]; written into ``a``'s copy.

        Plate: 0.  ``mt``: −½·ln cos(πa/W).  ``ct``: ln f(α) − ½·ln α.
        Finite for every a ≥ 0 (NaN only for NaN input).
        """
        x = np.minimum(a, self.upper_limit_m)
        if self.kind == "infinite_plate":
            x *= 0.0
            return x
        width = self._width
        if self.kind == "mt":
            x *= math.pi / width
            np.cos(x, out=x)
            np.log(x, out=x)
            x *= -0.5
            return x
        np.maximum(x, 1e-12 * width, out=x)
        x *= 1.0 / width  # α
        p = _compact_tension_factor_inplace(x, divide_by_sqrt_alpha=True)
        np.log(p, out=p)
        return p

    @property
    def _log_k0(self) -> float:
        """Additive constant of ln ΔK: ln(Δσ√π), ln(ΔP√π/(BW)) or ln(ΔP/(B√W))."""
        if self.kind == "infinite_plate":
            return math.log(self._delta_sigma) + 0.5 * math.log(math.pi)
        delta_p, thickness, width = self._specimen
        if self.kind == "mt":
            return math.log(delta_p / (thickness * width)) + 0.5 * math.log(math.pi)
        return math.log(delta_p / (thickness * math.sqrt(width)))

    def outside_validity(self, a: ArrayLike) -> NDArray[np.bool_]:
        """True where the crack is below the geometry's lower validity limit (SPEC §3).

        A relative round-off of 1e-12 is allowed, so a = 0.2·W exactly is valid.
        """
        return np.asarray(a, dtype=float) < self.lower_limit_m * (1.0 - 1e-12)


def make_geometry(cfg: ModelSpec) -> Geometry:
    """Build the :class:`Geometry` of a model configuration (SPEC §3).

    ``mt`` loaded by a stress range uses ΔP = Δσ·B·W (MPa·m² = MN).
    """
    g, load = cfg.geometry, cfg.load
    if g.type == "infinite_plate":
        if load.delta_sigma_mpa is None:
            raise ValueError("geometry 'infinite_plate' takes its load as delta_sigma_mpa")
        return Geometry(
            kind="infinite_plate",
            upper_limit_m=PLATE_UPPER_LIMIT_M,
            lower_limit_m=0.0,
            delta_sigma_mpa=float(load.delta_sigma_mpa),
        )
    if g.width_m is None or g.thickness_m is None:
        raise ValueError(f"geometry '{g.type}' requires width_m and thickness_m")
    width, thickness = float(g.width_m), float(g.thickness_m)
    if load.delta_p_n is not None:
        delta_p_mn = float(load.delta_p_n) / N_PER_MN
    elif g.type == "mt" and load.delta_sigma_mpa is not None:
        delta_p_mn = float(load.delta_sigma_mpa) * thickness * width
    else:
        raise ValueError(f"geometry '{g.type}' takes its load as delta_p_n")
    if g.type == "ct":
        upper, lower = ALPHA_UPPER * width, CT_ALPHA_LOWER * width
    else:
        upper, lower = ALPHA_UPPER * width / 2.0, 0.0
    return Geometry(
        kind=g.type,
        upper_limit_m=upper,
        lower_limit_m=lower,
        width_m=width,
        thickness_m=thickness,
        delta_p_mn=delta_p_mn,
    )


def critical_crack_length(cfg: ModelSpec, geometry: Geometry) -> float:
    """Critical crack length a_crit (SPEC §3).

    If ``critical_crack_m`` is given it is used, capped at the geometry's upper
    validity limit (a crack beyond it already counts as failed).  Otherwise the
    root of K_max(a) = ΔK(a)/(1−R) = K_IC is found with Brent's method on
    (1e-9·limit, limit).  If K_max stays below K_IC up to the limit, the limit is
    the critical length.  If K_max exceeds K_IC even at the smallest crack, the
    load cannot be carried and a ``ValueError`` is raised.
    """
    upper = geometry.upper_limit_m
    if cfg.critical_crack_m is not None:
        return min(float(cfg.critical_crack_m), upper)
    k_ic = cfg.fracture_toughness_mpa_sqrt_m
    if k_ic is None:
        raise ValueError("give critical_crack_m or fracture_toughness_mpa_sqrt_m")
    scale = 1.0 / (1.0 - cfg.stress_ratio)

    def excess(a: float) -> float:
        return float(geometry.delta_k_formula(a)) * scale - k_ic

    lo = 1e-9 * upper
    if excess(lo) >= 0.0:
        raise ValueError(
            "K_max exceeds fracture_toughness_mpa_sqrt_m even for a vanishing crack: "
            "the load is too high for this toughness"
        )
    if excess(upper) <= 0.0:
        return upper
    return float(brentq(excess, lo, upper, xtol=1e-15, rtol=1e-13, maxiter=200))


def _compact_tension_factor_inplace(alpha: Array, *, divide_by_sqrt_alpha: bool) -> Array:
    """f(α) of the E647 compact-tension formula (see :func:`compact_tension_factor`), or
    f(α)/√α, with few temporaries for the filter's hot path; ``alpha`` is overwritten."""
    p = alpha * -5.6
    for coef in (14.72, -13.32, 4.64):
        p += coef
        p *= alpha
    p += 0.886
    one_minus = np.subtract(1.0, alpha)
    root = np.sqrt(one_minus)
    root *= one_minus
    if divide_by_sqrt_alpha:
        root *= np.sqrt(alpha)
    alpha += 2.0
    p *= alpha
    p /= root
    return p
