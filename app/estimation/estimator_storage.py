"""The stored form of an :class:`~app.estimation.estimator.Estimator`: its snapshot as plain data and
as checksummed bytes, and the memory its arrays hold (SPEC §5 sessions).

:class:`StoredForm` is a base of ``Estimator``; restoring (``Estimator.from_snapshot``,
``Estimator.from_bytes``) stays with the class, which builds the estimator.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.estimation import serialization
from app.estimation.config import ModelConfig
from app.estimation.estimator_config import EstimatorConfig
from app.estimation.filter import ParticleCloud
from app.estimation.methods.base import Method

#: Key of the parameter snapshot the cloud keeps while its parameter arrays last.
KEPT_PARAMETERS = "parameter_snapshot"


class StoredForm:
    """An estimator's snapshot (:meth:`snapshot`, :meth:`to_bytes`, :meth:`parameters_bytes`) and its
    size in memory (:meth:`memory_bytes`)."""

    # set by Estimator.__init__
    model_cfg: ModelConfig
    estimator_cfg: EstimatorConfig
    cloud: ParticleCloud
    method: Method
    seed: int
    disturbance_scale: float
    life: int
    life_start_cycles: float
    readings_in_life: int
    record_floor: float

    def memory_bytes(self) -> int:
        """Bytes held by the session's arrays: particles, weights, method state, the WOA window
        and what is kept derived from the parameters (what a cache of sessions pays per session)."""
        c = self.cloud
        arrays = [c.a, c.log10_c, c.m, c.logw, c.window, *c.extras.values(), *self.method.state_arrays().values()]
        if c._w is not None:
            arrays.append(c._w)
        total = sum(int(np.asarray(x).nbytes) for x in arrays)
        for _, value in c._derived.values():
            total += sum(int(getattr(v, "nbytes", 0)) for v in (value if isinstance(value, tuple) else (value,)))
        return total

    # ------------------------------------------------------ serialisation
    def snapshot(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """The whole session as plain data: a JSON-able ``meta`` and named float64 arrays
        (:meth:`from_snapshot` restores it bit for bit; :mod:`app.estimation.serialization` encodes it)."""
        scalars, arrays = self.cloud.state_dict()
        method_arrays = self.method.state_arrays()
        if self.method.shift is not None:
            method_arrays.update(self.method.shift.state_arrays())
        meta = {
            "model": self.model_cfg.model_dump(mode="json"),
            "estimator": self.estimator_cfg.stored_dump(),
            "n_particles": self.cloud.n,
            "disturbance_scale": self.disturbance_scale,
            "seed": self.seed,
            "life": [self.life, self.life_start_cycles, self.readings_in_life,
                     None if math.isinf(self.record_floor) else self.record_floor],
            **scalars,
            "method_arrays": sorted(method_arrays),
        }
        arrays.update({f"method_{k}": v for k, v in method_arrays.items()})
        return meta, arrays

    def to_bytes(self, detach_parameters: bool = False) -> bytes:
        """Versioned, checksummed snapshot of the whole session (see serialization.py).

        With ``detach_parameters`` it leaves log10 C and m to :meth:`parameters_bytes`,
        which changes only when they do, and is about half the size.
        """
        meta, arrays = self.snapshot()
        return serialization.encode(meta, arrays, self.parameters_bytes() if detach_parameters else None)

    def parameters_bytes(self) -> bytes:
        """Checksummed snapshot of the static parameters, the same object while they do not change."""
        c = self.cloud
        return c.kept_for_parameters(KEPT_PARAMETERS, lambda: serialization.encode_parameters(c.log10_c, c.m))
