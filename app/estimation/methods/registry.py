"""The five methods by name, and the one way to make one (SPEC §4)."""

from __future__ import annotations

from app.estimation.filter import ParticleCloud
from app.estimation.methods.base import Method
from app.estimation.methods.coupling_aware import CouplingAware
from app.estimation.methods.pf_variants import PfMh, PfUpi
from app.estimation.methods.resample_move import ResampleMove

METHODS: dict[str, type[Method]] = {
    "pf": Method,
    "pf_mh": PfMh,
    "pf_upi": PfUpi,
    "coupling_aware": CouplingAware,
    "resample_move": ResampleMove,
}


def make_method(name: str, cloud: ParticleCloud, disturbance_scale: float) -> Method:
    """Instantiate the method ``name`` on ``cloud`` (SPEC §4)."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; choose one of {', '.join(METHODS)}")
    method = METHODS[name](cloud, disturbance_scale)
    if method.shift is not None:  # the extras in the order a restored cloud has them, so snapshots match bytewise
        cloud.extras = dict(sorted(cloud.extras.items()))
    return method
