"""What a fleet fit is asked for (:class:`FleetSettings`), and how few members it can work with (SPEC §6)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from app.estimation.bounds import Flag
from app.estimation.config import StrictConfig

#: Fewest usable components a fleet fit needs (SPEC §6).
MIN_COMPONENTS = 3
#: σ_w of a fit that does not fit the noise levels (the SPEC §4 default).
DEFAULT_PROCESS_NOISE = 0.05


class FleetTooSmall(ValueError):
    """Fewer than :data:`MIN_COMPONENTS` usable components; the message says which were left out."""


class FleetSettings(StrictConfig):
    """Settings of a fleet fit (the body of ``POST /v1/fleets/{name}/prior``, all optional)."""

    #: Members with fewer readings are left out (and reported).
    min_measurements: Annotated[int, Field(ge=4, le=10_000, strict=True)] = 8
    #: Fit the noise levels by likelihood; False keeps the SPEC defaults (σ_w = 0.05, no disturbance).
    tune_noise: Flag = True
    #: Check the fit on its own members, cross-fitted (the answer's ``scores``).
    cross_check: Flag = True
    #: Particles and members of that check.
    n_particles: Annotated[int, Field(ge=100, le=5000, strict=True)] = 500
    max_scored_components: Annotated[int, Field(ge=3, le=200, strict=True)] = 24
    seed: Annotated[int, Field(ge=0, le=2**53 - 1, strict=True)] = 0  # exact in every JSON reader, as an asset's
    #: The shared model-form correction g(a) of the log rate (SPEC §6): piecewise linear in the
    #: crack length (``crack``) or its logarithm (``log_crack``), or none.
    rate_correction: Literal["none", "crack", "log_crack"] = "none"
    #: Knots of g; None chooses their number by cross-validation over members (may choose none).
    rate_correction_knots: Annotated[int, Field(ge=3, le=24, strict=True)] | None = None
