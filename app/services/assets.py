"""Assets: creation with coupling-aware particle allocation, listing, deletion (SPEC §2.4, §5).

When an asset names a system, its ``coupling_aware`` components bound to units
of that system share ``particle_budget`` by the system's allocation (SPEC
§2.4) and get the disturbance scale ``σ_u · CL_i / max CL``. An explicit
``estimator.n_particles`` wins over the allocation. Without a budget the
allocation splits ``5000 × (number of such components)``.

A component whose prior names ``from_fleet`` is resolved first
(:mod:`app.services.fleet_priors`, SPEC §6): the fleet's latest fit goes under
the request's explicit fields, and the resolved model and estimator (the
disturbance scale among them) are what the allocation and the session use and
what is stored.
"""

from __future__ import annotations

import secrets
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session, selectinload

from app.config import get_settings
from app.db.models import Asset, Component, ComponentParameters, System
from app.estimation import Estimator, platform
from app.estimation.config import ModelConfig
from app.estimation.defaults import (
    DEFAULT_DISTURBANCE_SCALE,
    DEFAULT_N_PARTICLES,
    DEFAULTS_VERSION,
    new_component_estimator,
    resolved_estimator,
    resolved_model,
)
from app.estimation.estimator_config import EstimatorConfig
from app.estimation.serialization import snapshot_digest
from app.schemas.assets import MAX_SEED, AssetChange, AssetCreate, AssetPublic, ComponentPublic
from app.services.allocation import coupled_settings
from app.services.errors import Invalid, NotFound, asset_not_found
from app.services.fleet_priors import FleetPrior, fleet_prior, merged_estimator, merged_model, plain_model
from app.services.quotas import quota_guard
from app.services.session_store import session_cache
from app.services.systems import coupling_losses, get_system
from app.services.tenancy import tenant_row


def component_seed(asset_seed: int, position: int) -> int:
    """An independent, reproducible seed per component, derived from the asset's seed."""
    state = np.random.SeedSequence([asset_seed, position]).generate_state(1, np.uint64)[0]
    return int(state >> np.uint64(1))


@dataclass(frozen=True)
class ResolvedComponent:
    """A requested component with its ``from_fleet`` prior resolved: what is built and stored."""

    id: str
    unit_id: str | None
    fleet: str | None
    model: ModelConfig
    estimator: EstimatorConfig
    prior_source: dict[str, Any] | None = None


def resolve_components(session: Session, tenant: str, body: AssetCreate) -> list[ResolvedComponent]:
    """Every component's engine model and estimator, a ``from_fleet`` prior copied in (SPEC §6)
    and the creation defaults written in (:func:`~app.estimation.defaults.new_component_estimator`)."""
    fits: dict[str, FleetPrior] = {}
    out = []
    for i, comp in enumerate(body.components):
        loc: list[str | int] = ["components", i]
        name = comp.model.prior.from_fleet
        if name is None:
            model, estimator, source = plain_model(comp.model, [*loc, "model"]), comp.estimator, None
        else:
            prior = fleet_prior(session, tenant, name, [*loc, "model", "prior", "from_fleet"], fits)
            defaults = prior.defaults(comp.estimator.method)
            model = merged_model(comp.model, defaults, [*loc, "model"])
            estimator = merged_estimator(comp.estimator, defaults, [*loc, "estimator"])
            source = prior.source
        estimator = new_component_estimator(estimator, model)
        out.append(ResolvedComponent(id=comp.id, unit_id=comp.unit_id, fleet=comp.fleet or body.fleet or name,
                                     model=model, estimator=estimator, prior_source=source))
    return out


def _resolve(components: Sequence[ResolvedComponent], particle_budget: int | None,
             system: System | None) -> list[tuple[int, float]]:
    """(particles, disturbance scale) per component, in request order."""
    #: request position → unit of each coupling-aware component
    coupled: dict[int, str] = {}
    losses: dict[str, float] = coupling_losses(system) if system is not None else {}
    for i, comp in enumerate(components):
        if comp.unit_id is None:
            continue
        if system is None:
            raise Invalid.at(["components", i, "unit_id"],
                             "unit_id needs the asset to name a system_id")
        if comp.unit_id not in losses:
            raise Invalid.at(["components", i, "unit_id"],
                             f"unit {comp.unit_id!r} is not a unit of system {system.id}")
        if comp.estimator.method == "coupling_aware":
            coupled[i] = comp.unit_id

    counts: dict[int, int] = {}
    scales: dict[int, float] = {}
    if coupled:
        units = list(coupled.values())
        if len(set(units)) != len(units):
            raise Invalid.at(["components"],
                             "two coupling-aware components are bound to the same unit")
        try:
            settings = coupled_settings(coupled, losses, particle_budget, dict.fromkeys(coupled),
                                        {i: components[i].estimator.disturbance_scale for i in coupled})
        except ValueError as exc:
            raise Invalid.at(["particle_budget"], str(exc)) from exc
        for i, (n, sigma) in settings.items():
            counts[i], scales[i] = n, sigma
    resolved = []
    for i, comp in enumerate(components):
        n = comp.estimator.n_particles or counts.get(i) or DEFAULT_N_PARTICLES
        if i in scales:
            sigma = scales[i]
        else:
            given = comp.estimator.disturbance_scale
            sigma = DEFAULT_DISTURBANCE_SCALE if given is None else given
        resolved.append((n, float(sigma)))
    _within_particle_limits([n for n, _ in resolved], [comp.estimator.n_particles for comp in components])
    _within_work_limits([comp.estimator for comp in components], [n for n, _ in resolved])
    return resolved


def _within_particle_limits(counts: Sequence[int], asked: Sequence[int | None]) -> None:
    """422 naming the limit (``MAX_PARTICLES_PER_COMPONENT``, ``MAX_PARTICLES_PER_ASSET``) a request exceeds."""
    settings = get_settings()
    for i, n in enumerate(counts):
        if n > settings.max_particles_per_component:
            where: list[str | int] = (["components", i, "estimator", "n_particles"] if asked[i]
                                      else ["particle_budget"])
            raise Invalid.at(where, f"{n:,} particles exceed the limit of {settings.max_particles_per_component:,} "
                                    "per component (MAX_PARTICLES_PER_COMPONENT)")
    total = sum(counts)
    if total > settings.max_particles_per_asset:
        raise Invalid.at(["components"],
                         f"{total:,} particles in all exceed the limit of {settings.max_particles_per_asset:,} "
                         "per asset (MAX_PARTICLES_PER_ASSET)")


def _within_work_limits(estimators: Sequence[EstimatorConfig], counts: Sequence[int]) -> None:
    """422 naming the limit (``MAX_METROPOLIS_MOVES``, ``MAX_WOA_EVALUATIONS``) that a component's
    per-reading work would exceed: Metropolis rounds × N, WOA iterations × window × N."""
    settings = get_settings()
    for i, (est, n) in enumerate(zip(estimators, counts, strict=True)):
        where: list[str | int] = ["components", i, "estimator"]
        if est.method == "pf_mh" or est.resampler == "metropolis":
            moves = est.metropolis_rounds * n
            if moves > settings.max_metropolis_moves:
                raise Invalid.at([*where, "metropolis_rounds"],
                                 f"{est.metropolis_rounds:,} Metropolis rounds × {n:,} particles = {moves:,} moves "
                                 f"per resampling exceed the limit of {settings.max_metropolis_moves:,} "
                                 "(MAX_METROPOLIS_MOVES)")
        if est.method == "coupling_aware":
            evaluations = est.woa.iterations * est.woa.window * n
            if evaluations > settings.max_woa_evaluations:
                message = (f"{est.woa.iterations:,} WOA iterations × a window of {est.woa.window:,} × {n:,} "
                           f"particles = {evaluations:,} evaluations per reading exceed the limit of "
                           f"{settings.max_woa_evaluations:,} (MAX_WOA_EVALUATIONS)")
                raise Invalid(message, errors=[{"loc": [*where, "woa", field], "msg": message}
                                               for field in ("iterations", "window")])


def new_estimator(comp: ResolvedComponent, n_particles: int, disturbance_scale: float,
                  seed: int, position: int) -> Estimator:
    try:
        return Estimator.create(model=comp.model, estimator=comp.estimator, n_particles=n_particles,
                                disturbance_scale=disturbance_scale, seed=seed)
    except ValueError as exc:
        raise Invalid.at(["components", position, "model"], str(exc)) from exc


def _first_snapshot(component: Component, est: Estimator) -> None:
    """A new component's snapshot, before any record (ORM; committed with the asset)."""
    parameters = est.parameters_bytes()
    component.state = est.to_bytes(detach_parameters=True)
    component.snapshot_seq = 0
    component.snapshot_platform = platform.current()
    component.parameters = ComponentParameters(digest=snapshot_digest(parameters), snapshot=parameters)


def create_asset(session: Session, tenant: str, body: AssetCreate) -> Asset:
    system = None
    if body.system_id is not None:
        try:
            system = get_system(session, tenant, body.system_id)
        except NotFound:
            raise Invalid.at(["system_id"], f"system {body.system_id!r} does not exist") from None
    components = resolve_components(session, tenant, body)
    resolved = _resolve(components, body.particle_budget, system)
    seed = body.seed if body.seed is not None else secrets.randbits(MAX_SEED.bit_length())
    asset = Asset(id=str(uuid.uuid4()), tenant=tenant, name=body.name, system_id=body.system_id,
                  particle_budget=body.particle_budget, fleet=body.fleet, labels=list(body.labels), seed=seed,
                  version=0)
    for position, (comp, (n, sigma)) in enumerate(zip(components, resolved, strict=True)):
        cseed = component_seed(seed, position)
        est = new_estimator(comp, n, sigma, cseed, position)
        asset.components.append(Component(
            id=comp.id, position=position, unit_id=comp.unit_id, fleet=comp.fleet,
            model=resolved_model(comp.model), estimator=resolved_estimator(comp.estimator),
            defaults_version=DEFAULTS_VERSION,
            method=comp.estimator.method, n_particles=n, disturbance_scale=sigma, seed=cseed,
            last_cycles=None, n_measurements=0, prior_source=comp.prior_source,
        ))
        _first_snapshot(asset.components[-1], est)
    # counted and stored under the tenant's lock: the snapshots are made before it is taken
    with quota_guard(session, tenant, [n for n, _ in resolved]):
        session.add(asset)
        session.commit()
    return asset


def get_asset(session: Session, tenant: str, asset_id: str) -> Asset:
    """The tenant's asset with its components, or NotFound (another tenant's id is not found either)."""
    asset = tenant_row(session, Asset, tenant, asset_id, [selectinload(Asset.components)])
    if asset is None:
        raise asset_not_found(asset_id)
    return asset


def change_asset(session: Session, tenant: str, asset_id: str, body: AssetChange) -> Asset:
    """Set the asset's labels (the tenant's asset only: another's is a 404); nothing else changes."""
    asset = get_asset(session, tenant, asset_id)
    asset.labels = list(body.labels)
    session.commit()
    return asset


def list_assets(session: Session, tenant: str, limit: int, offset: int) -> tuple[list[Asset], int]:
    total = session.scalar(select(func.count()).select_from(Asset).where(Asset.tenant == tenant))
    rows = session.scalars(
        select(Asset).where(Asset.tenant == tenant).options(selectinload(Asset.components))
        .order_by(Asset.created_at, Asset.id).limit(limit).offset(offset)
    ).all()
    return list(rows), int(total or 0)


def count_assets(session: Session) -> int:
    return int(session.scalar(select(func.count()).select_from(Asset)) or 0)


def delete_asset(db: Session, tenant: str, asset_id: str) -> None:
    asset = get_asset(db, tenant, asset_id)
    db.delete(asset)
    db.commit()
    session_cache().drop(asset_id)


def asset_public(asset: Asset) -> AssetPublic:
    """The asset as the API answers it (``AssetPublic``): its components with their resolved settings."""
    return AssetPublic(
        id=asset.id, name=asset.name, system_id=asset.system_id, particle_budget=asset.particle_budget,
        seed=asset.seed, fleet=asset.fleet, labels=list(asset.labels or []), created_at=asset.created_at,
        components=[ComponentPublic(id=c.id, unit_id=c.unit_id, n_particles=c.n_particles,
                                    disturbance_scale=c.disturbance_scale, method=c.method, fleet=c.fleet,
                                    model=c.model, estimator=c.estimator, defaults_version=c.defaults_version,
                                    prior_source=c.prior_source, unit_removed=bool(c.unit_removed),
                                    initial=c.initial,
                                    rebuilt_on_other_platform=bool(c.rebuilt_on_other_platform))
                    for c in asset.components],
    )
