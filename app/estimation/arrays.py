"""The array type of the estimation engine.

The engine never loops over particles: every per-particle quantity (crack
lengths, Paris parameters, disturbances, log-weights, hitting times) is a
float64 array with one entry per particle, or a stack of such rows (d, N), and
each step of the filter is a handful of whole-array operations on the cloud.
:data:`Array` names that type once for the whole package; integer index arrays
(``NDArray[np.intp]``) and masks (``NDArray[np.bool_]``) are spelled out where
they occur.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
