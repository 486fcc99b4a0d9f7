"""Reads of an asset's sessions: state, RUL with the series system, history (SPEC §4.3, §5)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session, object_session

from app.config import get_settings
from app.db.models import Asset, HistoryEntry, Measurement
from app.estimation import Estimator
from app.estimation.duty import Duty
from app.estimation.rul.distribution import series_system
from app.estimation.rul.summary import summarise_rul
from app.services import session_store
from app.services.errors import Invalid
from app.services.life_records import asset_renewals, life_filter
from app.services.locks import ASSET_LOCKS

SYSTEM_SAMPLES = 10_000


def load_sessions(asset: Asset) -> dict[str, Estimator]:
    """The asset's sessions at its stored version (cached, or its snapshots and the records after
    them), read in the transaction ``asset`` was loaded in. The caller holds the asset's lock."""
    db = object_session(asset)
    if db is None:
        raise RuntimeError(f"asset {asset.id} is not attached to a database session")
    return session_store.load(db.connection(), asset.tenant, asset.id)[1]


def asset_state(asset: Asset) -> dict[str, Any]:
    with ASSET_LOCKS.hold(asset.id):
        sessions = load_sessions(asset)
        blocks = [{"id": c.id, **sessions[c.id].state(), "unit_removed": bool(c.unit_removed)}
                  for c in asset.components]
    return {"asset_id": asset.id, "components": blocks}


def _pick(asset: Asset, component: str | None) -> list[str]:
    ids = [c.id for c in asset.components]
    if component is None:
        return ids
    if component not in ids:
        raise Invalid.at(["query", "component"], f"asset has no component {component!r}")
    return [component]


def _duties(asset: Asset, future_duty: Sequence[Mapping[str, Any]] | None,
            component: str | None = None) -> dict[str, Duty | None]:
    """Each component's duty from a forecast's ``future_duty`` (None: its default duty), checked against
    its geometry; 422 at ``future_duty`` naming the block and field otherwise (SPEC §7.4). With
    ``component`` the duty is that component's alone (the others keep their default duty), so an
    asset whose components take different load kinds can be asked about each."""
    duties: dict[str, Duty | None] = {c.id: None for c in asset.components}
    if future_duty is None:
        return duties
    for c in asset.components:
        if component is not None and c.id != component:
            continue
        geometry = (c.model or {}).get("geometry", {}).get("type", "")
        try:
            duties[c.id] = Duty.from_dicts(list(future_duty), geometry)
        except ValueError as exc:
            msg = str(exc).replace("duty[", "future_duty[")
            if len(asset.components) > 1:
                msg = f"component {c.id!r}: {msg}"
            raise Invalid.at(["body", "future_duty"], msg) from None
    return duties


def asset_rul(asset: Asset, component: str | None, quantiles: Sequence[float],
              horizon_cycles: float | None, mode: str,
              future_duty: Sequence[Mapping[str, Any]] | None = None) -> dict[str, Any]:
    """Per-component RUL summaries and the series-system RUL (first failure of all components).

    Each component's RUL distribution is computed once and serves both its own
    summary and the system's paired samples.  A stochastic one is refused (422) before it
    starts when it would simulate more than ``MAX_STOCHASTIC_RUL_PARTICLE_STEPS``.  Every block
    counts from its component's clock (``as_of_cycles``) and states the duty it assumed: the given
    ``future_duty`` for every component (a forecast, nothing stored), else each one's latest load
    until failure (SPEC §7.4).
    """
    chosen = _pick(asset, component)
    qs = tuple(quantiles)
    duties = _duties(asset, future_duty, component)
    with ASSET_LOCKS.hold(asset.id):
        sessions = load_sessions(asset)
        horizons: dict[str, float | None] = {c.id: horizon_cycles for c in asset.components}
        if mode == "stochastic":
            horizons = {cid: sessions[cid].stochastic_horizon(horizon_cycles, duty=duties[cid]) for cid in horizons}
            _within_stochastic_budget(sessions, horizons, horizon_cycles)
        try:
            dists = {c.id: sessions[c.id].rul_distribution(horizon_cycles=horizons[c.id], mode=mode,
                                                           duty=duties[c.id])
                     for c in asset.components}
        except ValueError as exc:  # a load history since the last reading too long to join the duty
            raise Invalid.at(["body", "future_duty"] if future_duty is not None else [], str(exc)) from None
        cycles = {cid: est.as_of_cycles for cid, est in sessions.items()}
        lives = {cid: est.life for cid, est in sessions.items()}
        assumed = {cid: (duties[cid] or est.default_duty()).as_dicts() for cid, est in sessions.items()}
    blocks = [{"id": cid, **summarise_rul(dists[cid], cycles_now=cycles[cid], quantiles=qs,
                                          horizon_cycles=horizon_cycles),
               "as_of_cycles": cycles[cid], "assumed_duty": assumed[cid], "life": lives[cid]}
              for cid in dists if cid in chosen]
    if len(dists) == 1:
        system_dist = next(iter(dists.values()))
    else:
        rng = np.random.default_rng([asset.seed, asset.version, 7])
        system_dist = series_system(list(dists.values()), rng, SYSTEM_SAMPLES)
    system = summarise_rul(system_dist, cycles_now=max(cycles.values()), quantiles=qs,
                           horizon_cycles=horizon_cycles)
    system["as_of_cycles"] = max(cycles.values())
    # the system states the duty when one was given for all its components
    system["assumed_duty"] = None if future_duty is None or component is not None else next(iter(assumed.values()))
    return {"asset_id": asset.id, "components": blocks, "system": system}


def _within_stochastic_budget(sessions: Mapping[str, Estimator], horizons: Mapping[str, float | None],
                              asked: float | None) -> None:
    """422 at ``horizon_cycles`` when the asset's stochastic RUL would simulate more particle-steps
    than ``MAX_STOCHASTIC_RUL_PARTICLE_STEPS`` (every component's, the system needs them all)."""
    limit = get_settings().max_stochastic_rul_particle_steps
    work = sum(sessions[cid].stochastic_work(h) for cid, h in horizons.items() if h is not None)
    if work > limit:
        horizon = f"a horizon of {asked:g} cycles" if asked is not None else "the default horizon"
        raise Invalid.at(["query", "horizon_cycles"],
                         f"a stochastic RUL to {horizon} simulates {work:,} particle-steps over the asset's "
                         f"components, more than the limit of {limit:,} (MAX_STOCHASTIC_RUL_PARTICLE_STEPS); "
                         "ask for a shorter horizon_cycles, or mode=quadrature")


def asset_history(db: Session, asset: Asset, component: str | None, limit: int,
                  offset: int, life: int | None = None) -> tuple[list[dict[str, Any]], int]:
    chosen = _pick(asset, component)
    where = [HistoryEntry.asset_id == asset.id, HistoryEntry.component_id.in_(chosen)]
    if life is not None:
        where.append(life_filter(asset_renewals(db, asset.id), chosen, life, HistoryEntry.cycles,
                                 HistoryEntry.component_id))
    total = db.scalar(select(func.count()).select_from(HistoryEntry).where(*where))
    rows = db.scalars(select(HistoryEntry).where(*where).order_by(HistoryEntry.seq)
                           .limit(limit).offset(offset)).all()
    items = [{"component": r.component_id, "seq": r.seq, "cycles": r.cycles, "as_of_cycles": r.cycles, **r.summary}
             for r in rows]
    return items, int(total or 0)


def asset_measurements(db: Session, asset: Asset, component: str | None, limit: int,
                       offset: int, include_retracted: bool = False,
                       life: int | None = None) -> tuple[list[Measurement], int]:
    """The stored measurements in the order applied; retracted ones only with ``include_retracted``;
    one life's (SPEC §8.2) with ``life``."""
    chosen = _pick(asset, component)
    where = [Measurement.asset_id == asset.id, Measurement.component_id.in_(chosen)]
    if life is not None:
        where.append(life_filter(asset_renewals(db, asset.id), chosen, life, Measurement.cycles,
                                 Measurement.component_id))
    if not include_retracted:
        where.append(Measurement.retracted_at.is_(None))
    total = db.scalar(select(func.count()).select_from(Measurement).where(*where))
    rows = db.scalars(select(Measurement).where(*where).order_by(Measurement.seq)
                           .limit(limit).offset(offset)).all()
    return list(rows), int(total or 0)
