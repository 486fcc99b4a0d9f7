"""The ``model`` of a component in ``POST /v1/assets``: the engine's model, or one from a fleet (SPEC §6).

:class:`ModelIn` is the engine's :class:`~app.estimation.config.ModelConfig`
with one addition: ``prior.from_fleet`` names a fleet whose latest fit supplies
the Paris prior and the noise levels (``measurement_noise_m``, ``process_noise``,
``reference_cycles``). With ``from_fleet`` those may be omitted; without it the
model is validated by ``ModelConfig`` itself, so the rules and the error
locations are exactly the engine's. The service resolves a ``ModelIn`` into a
``ModelConfig`` (:mod:`app.services.fleet_priors`) before any estimator sees it.
"""

from __future__ import annotations

from typing import Any

from pydantic import ModelWrapValidatorHandler, model_validator

from app.estimation.bounds import NoiseSd
from app.estimation.config import ModelConfig, PriorConfig
from app.schemas.fleets import FleetName


def names_fleet(data: Any) -> bool:
    """Whether a raw model object asks for a fleet prior (``prior.from_fleet`` present)."""
    prior = data.get("prior") if isinstance(data, dict) else None
    return isinstance(prior, dict) and prior.get("from_fleet") is not None


class PriorIn(PriorConfig):
    """A component prior; with ``from_fleet`` the Paris part may be left to the fleet's fit.

    With ``from_fleet``, an explicit ``paris`` block, or both ``log10_c`` and
    ``m``, wins over the fleet's joint prior; ``crack_m`` is always the
    component's own.
    """

    from_fleet: FleetName | None = None

    @model_validator(mode="after")
    def _one_form(self) -> "PriorIn":  # replaces PriorConfig's rule of the same name
        if self.from_fleet is None:
            self.check_one_form()
            return self
        if self.paris is not None and (self.log10_c is not None or self.m is not None):
            raise ValueError("give either paris (joint) or log10_c and m (independent), not both")
        if (self.log10_c is None) != (self.m is None):
            raise ValueError("with from_fleet, give both log10_c and m, or paris, or neither "
                             "(the fleet's joint prior)")
        return self


class ModelIn(ModelConfig):
    """A component model as posted: ``ModelConfig``, or a partial one naming ``prior.from_fleet``."""

    prior: PriorIn
    measurement_noise_m: NoiseSd | None = None  # type: ignore[assignment]  # redeclared: a fleet may supply it

    @model_validator(mode="wrap")
    @classmethod
    def _engine_rules_without_a_fleet(cls, data: Any,
                                      handler: ModelWrapValidatorHandler["ModelIn"]) -> "ModelIn":
        if not names_fleet(data):
            ModelConfig.model_validate(_without_null_fleet(data))  # the engine's errors, at its locations
        return handler(data)


def _without_null_fleet(data: Any) -> Any:
    """``data`` without a ``prior.from_fleet`` given as null, which the document allows and means none."""
    prior = data.get("prior") if isinstance(data, dict) else None
    if isinstance(prior, dict) and "from_fleet" in prior:
        return {**data, "prior": {k: v for k, v in prior.items() if k != "from_fleet"}}
    return data
