"""Measurement model of the crack length (SPEC §3).

A measurement is ``y = a + v``: the true crack plus noise.  ``gaussian`` takes
v ~ N(0, σ²); ``student_t`` takes v ~ σ·t_ν with ν = 4, whose heavy tails keep
the filter from collapsing onto an outlier.  For the Student-t, ``σ`` is the
scale parameter (the density near zero matches the Gaussian's shape; the sd of
t₄ is σ·√2).  Both return the full, normalised log density so log-likelihoods
of different measurements and models are comparable.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from app.estimation.arrays import Array

#: Degrees of freedom of the robust Student-t likelihood (SPEC §3).
STUDENT_T_DOF = 4

_GAUSS_CONST = -0.5 * math.log(2.0 * math.pi)
_T_CONST = (
    math.lgamma((STUDENT_T_DOF + 1) / 2.0)
    - math.lgamma(STUDENT_T_DOF / 2.0)
    - 0.5 * math.log(STUDENT_T_DOF * math.pi)
)


def log_likelihood(
    y: float,
    a: ArrayLike,
    sigma: float,
    kind: Literal["gaussian", "student_t"] = "gaussian",
) -> Array:
    """Log density ln p(y | a) of one measurement for each particle (SPEC §3).

    gaussian:  −½z² − ln σ − ½ln 2π,          z = (y − a)/σ
    student_t: lnΓ(5/2) − lnΓ(2) − ½ln 4π − ln σ − (5/2)·ln(1 + z²/4)
    """
    if not (isinstance(sigma, (int, float, np.floating)) and math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be a positive finite number, got {sigma!r}")
    if not math.isfinite(float(y)):
        raise ValueError(f"measurement must be finite, got {y!r}")
    z = np.subtract(float(y), a, dtype=float)
    z /= sigma
    z *= z
    if kind == "gaussian":
        z *= -0.5
        z += _GAUSS_CONST - math.log(sigma)
        return z
    if kind == "student_t":
        z /= STUDENT_T_DOF
        np.log1p(z, out=z)
        z *= -0.5 * (STUDENT_T_DOF + 1)
        z += _T_CONST - math.log(sigma)
        return z
    raise ValueError(f"unknown likelihood {kind!r}; use 'gaussian' or 'student_t'")
