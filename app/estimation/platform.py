"""The platform a session's numbers were made on: what "bit for bit" is scoped to (SPEC §5 sessions).

The same seed and the same records give the same state bit for bit on one platform: the same
numpy build and the same SIMD kernels it dispatches on the CPU. Another machine (AVX-512
against AVX2, say) may round the last bit of a sum differently, and a resampling decision on
that bit sends the cloud down another, equally valid path. A stored snapshot therefore names
the platform it was made on, and an estimator is continued from it only on that platform.

A platform is a small JSON-able dict: the numpy version, the machine architecture and the
SIMD targets numpy dispatches here (its compiled baseline, and those of its dispatch targets
the CPU supports and ``NPY_DISABLE_CPU_FEATURES`` leaves on).
"""

from __future__ import annotations

import importlib
import platform as _platform
from functools import lru_cache
from typing import Any

import numpy as np

try:  # numpy 2
    _umath = importlib.import_module("numpy._core._multiarray_umath")
except ImportError:  # pragma: no cover - numpy 1.x
    _umath = importlib.import_module("numpy.core._multiarray_umath")

#: The keys of a platform, in their order.
KEYS = ("numpy", "machine", "simd")


def describe(numpy_version: str, machine: str, simd: list[str]) -> dict[str, Any]:
    """A platform as stored: ``{"numpy", "machine", "simd"}``."""
    return {"numpy": str(numpy_version), "machine": str(machine), "simd": [str(s) for s in simd]}


@lru_cache(maxsize=1)
def _current() -> tuple[str, str, tuple[str, ...]]:
    features: dict[str, bool] = dict(getattr(_umath, "__cpu_features__", {}))
    baseline = list(getattr(_umath, "__cpu_baseline__", []))
    dispatch = list(getattr(_umath, "__cpu_dispatch__", []))
    simd = [*baseline, *(target for target in dispatch if features.get(target))]
    return np.__version__, _platform.machine(), tuple(simd)


def current() -> dict[str, Any]:
    """This process's platform (computed once: the kernels do not change while it runs)."""
    numpy_version, machine, simd = _current()
    return describe(numpy_version, machine, list(simd))


def same(stored: dict[str, Any] | None, here: dict[str, Any] | None = None) -> bool:
    """Whether a snapshot made on ``stored`` continues bit for bit on ``here`` (this platform by default).

    A snapshot that names no platform (stored before platforms were recorded) is taken to be
    from this one: it was made by the build that served the database before the upgrade.
    """
    if stored is None:
        return True
    here = current() if here is None else here
    return all(stored.get(key) == here.get(key) for key in KEYS)
