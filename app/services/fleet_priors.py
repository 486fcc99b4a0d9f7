"""Resolving a component's ``from_fleet`` prior at creation (SPEC §6).

The tenant's latest succeeded fit of the named fleet supplies what a new
member copies (:func:`~app.estimation.fleet.member.component_defaults`): the joint
(log10 C, m) prior, the model's noise levels and the estimator's disturbance
settings. They go *under* the request: a field the request sets explicitly
wins (``paris`` or ``log10_c`` and ``m`` in the prior; ``measurement_noise_m``,
``process_noise``, ``reference_cycles`` in the model; any estimator field), and
the merged objects are validated by the engine's own models. The result is a
copy, so a later refit never changes the component.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ValidationError
from sqlalchemy.orm import Session

from app.estimation.config import ModelConfig
from app.estimation.estimator_config import EstimatorConfig
from app.estimation.fleet.member import component_defaults
from app.schemas.component_model import ModelIn
from app.services.errors import Invalid
from app.services.fleets import latest_succeeded

Loc = list[str | int]


@dataclass(frozen=True)
class FleetPrior:
    """A stored fit a new member copies from, and where it came from."""

    result: dict[str, Any]
    source: dict[str, Any]

    def defaults(self, method: str) -> dict[str, Any]:
        """What a member of ``method`` copies: a method without a disturbance gets the
        noise levels fitted without one (:func:`~app.estimation.fleet.member.component_defaults`)."""
        return component_defaults(self.result, method)


def fleet_prior(session: Session, tenant: str, name: str, loc: Loc,
                cache: dict[str, FleetPrior] | None = None) -> FleetPrior:
    """The defaults of the tenant's latest succeeded fit of ``name``; 422 at ``loc`` when there is none."""
    if cache is not None and name in cache:
        return cache[name]
    row = latest_succeeded(session, tenant, name)
    if row is None or row.result is None:
        raise Invalid.at(loc, f"fleet {name!r} has no succeeded prior fit "
                              f"(POST /v1/fleets/{name}/prior fits one from its members)")
    prior = FleetPrior(
        result=row.result,
        source={"fleet": name, "fit_id": row.id,
                "fitted_at": row.finished_at.isoformat() if row.finished_at else None},
    )
    if cache is not None:
        cache[name] = prior
    return prior


def _explicit(obj: BaseModel) -> dict[str, Any]:
    """The fields the request set (``model_fields_set``, recursively), without nulls."""
    return obj.model_dump(mode="json", exclude_unset=True, exclude_none=True)


def _validated(cls: type[ModelConfig] | type[EstimatorConfig], data: dict[str, Any], loc: Loc
               ) -> Any:
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        errors = [{"loc": [*loc, *e["loc"]], "msg": e["msg"].removeprefix("Value error, ")}
                  for e in exc.errors()]
        raise Invalid(f"Invalid {'.'.join(str(p) for p in errors[0]['loc'])}: {errors[0]['msg']}",
                      errors=errors) from None


def plain_model(model: ModelIn, loc: Loc) -> ModelConfig:
    """A model without ``from_fleet`` as the engine's ``ModelConfig`` (validated identically)."""
    return _validated(ModelConfig, model.model_dump(mode="json", exclude_none=True), loc)


def merged_model(model: ModelIn, defaults: dict[str, Any], loc: Loc) -> ModelConfig:
    """The fleet's prior and noise levels under the request's explicit model fields."""
    explicit = _explicit(model)
    prior = dict(explicit.get("prior", {}))
    prior.pop("from_fleet", None)
    if "paris" not in prior and "log10_c" not in prior:
        prior["paris"] = defaults["prior"]["paris"]
    return _validated(ModelConfig, {**defaults["model"], **explicit, "prior": prior}, loc)


def merged_estimator(estimator: EstimatorConfig, defaults: dict[str, Any], loc: Loc) -> EstimatorConfig:
    """The fleet's disturbance settings under the request's explicit estimator fields."""
    base = {k: v for k, v in defaults["estimator"].items() if v is not None}
    return _validated(EstimatorConfig, {**base, **_explicit(estimator)}, loc)
