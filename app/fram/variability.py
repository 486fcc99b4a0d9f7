"""AHP-weighted variability of coupling units (SPEC §2.2).

Each unit gives two probability vectors over the condition states (intact,
tolerable, affected, failed): one for *timing*, one for *precision*. The AHP
state matrix turns the states into a severity vector ``ω``; the dimension matrix
weighs timing against precision (``w_T, w_P``). The variability
``A_i = w_T·(p_T,i·ω) + w_P·(p_P,i·ω)`` is the expected severity of a unit's
output variation — a unit likely to be "affected" or "failed" scores high.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def variability(
    p_timing: ArrayLike, p_precision: ArrayLike, w_T: float, w_P: float, omega: ArrayLike
) -> float | NDArray[np.float64]:
    """Variability ``A_i`` (SPEC §2.2); vectorised: rows of an (n, 4) array are units.

    Returns a float for single 4-vectors and an array of n values for (n, 4) inputs.
    """
    pt = np.asarray(p_timing, dtype=float)
    pp = np.asarray(p_precision, dtype=float)
    om = np.asarray(omega, dtype=float)
    if om.shape != (4,):
        raise ValueError(f"omega must have 4 entries, got shape {list(om.shape)}")
    if pt.shape != pp.shape or pt.shape[-1:] != (4,) or pt.ndim > 2:
        raise ValueError(
            f"p_timing and p_precision must both be 4-vectors or (n, 4) arrays, "
            f"got {list(pt.shape)} and {list(pp.shape)}"
        )
    a = float(w_T) * (pt @ om) + float(w_P) * (pp @ om)
    return float(a) if np.ndim(a) == 0 else a
