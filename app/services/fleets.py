"""Fleets: population-prior fits from the stored raw measurements of a fleet's members (SPEC §6).

A fleet is the set of the tenant's components labelled with its name. A fit
gathers every member's stored measurements (cycle order), hands them to the
engine's :func:`~app.estimation.fleet.fit.fit_fleet` and stores the answer in
``fleet_fits`` with its provenance (members, counts, settings, times).

Small fits run in the request and are stored only when they succeed, so a
rejected fit (422) stores nothing. A fit over more than
``FLEET_FIT_SYNC_MAX_MEASUREMENTS`` measurements, one whose measurements times the
members its check scores exceed ``FLEET_FIT_SYNC_MAX_WORK``, or one asked for with
``wait=false``, is stored as ``running`` and computed by a daemon thread with
its own database session, which writes the result or the failure to the row.
A ``running`` row older than :data:`STALE_AFTER` (its server stopped, say) is
reported as failed.
"""

from __future__ import annotations

import logging
import math
import threading
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

import numpy as np
from sqlalchemy import and_, func, select, update
from sqlalchemy.orm import Session, sessionmaker

from app.config import get_settings
from app.db.models import Asset, Component, FleetFitRecord, LifeRecord, Measurement, utcnow
from app.db.session import sqlite_write_turn
from app.estimation.bounds import STORED
from app.estimation.config import ModelConfig
from app.estimation.fleet.component import ComponentHistory
from app.estimation.fleet.fit import fit_fleet
from app.estimation.fleet.settings import MIN_COMPONENTS, FleetSettings, FleetTooSmall
from app.estimation.fleet.validation import COVERAGE_WARN
from app.schemas.fleets import FleetFitPublic
from app.services.errors import Invalid, NotFound
from app.services.tenancy import tenant_row

log = logging.getLogger("app.fleets")

#: A ``running`` fit older than this is reported as failed.
STALE_AFTER = timedelta(minutes=10)
STALE_ERROR = ("the fit did not finish within 10 minutes (the server running it may have stopped); "
               "start a new fit")
UNEXPECTED_ERROR = "the fit failed unexpectedly; the error has been logged"


@dataclass(frozen=True)
class Member:
    """One fleet member and its stored readings, in cycle order."""

    asset_id: str
    component_id: str
    model: dict[str, Any]
    cycles: list[float]
    values: list[float]
    #: the component's life these readings are (SPEC §8.2); a renewed component gives one member per life
    life: int = 1
    #: whether the component was renewed: its lives are named apart
    renewed: bool = False

    @property
    def key(self) -> str:
        base = f"{self.asset_id}/{self.component_id}"
        return f"{base}/life-{self.life}" if self.renewed else base

    def provenance(self) -> dict[str, Any]:
        return {"key": self.key, "asset_id": self.asset_id, "component_id": self.component_id,
                "n_measurements": len(self.cycles), "life": self.life}

    def history(self) -> ComponentHistory:
        return ComponentHistory(key=self.key, model=ModelConfig.model_validate(self.model, context=STORED),
                                cycles=np.asarray(self.cycles, dtype=float),
                                values=np.asarray(self.values, dtype=float))


def fleet_not_found(name: str) -> NotFound:
    return NotFound(f"fleet {name!r} has no components")


def gather_members(session: Session, tenant: str, name: str) -> list[Member]:
    """Every component of ``tenant`` labelled ``name`` with its live stored measurements (raises 404 if none).

    A retracted measurement no longer counts, here as in a replay: its cycles may have been taken
    by a new reading, and the value it carried must not shape the fleet's prior.
    """
    comps = session.execute(
        select(Component.asset_id, Component.id, Component.model)
        .join(Asset, Asset.id == Component.asset_id)
        .where(Asset.tenant == tenant, Component.fleet == name)
        .order_by(Asset.created_at, Asset.id, Component.position)
    ).all()
    if not comps:
        raise fleet_not_found(name)
    readings: dict[tuple[str, str], tuple[list[float], list[float]]] = {
        (c.asset_id, c.id): ([], []) for c in comps}
    rows = session.execute(
        select(Measurement.asset_id, Measurement.component_id, Measurement.cycles, Measurement.value)
        .join(Component, and_(Component.asset_id == Measurement.asset_id,
                              Component.id == Measurement.component_id))
        .join(Asset, Asset.id == Measurement.asset_id)
        .where(Asset.tenant == tenant, Component.fleet == name, Measurement.retracted_at.is_(None))
        .order_by(Measurement.asset_id, Measurement.component_id, Measurement.cycles)
    ).all()
    for r in rows:
        cycles, values = readings[(r.asset_id, r.component_id)]
        cycles.append(float(r.cycles))
        values.append(float(r.value))
    starts = _renewal_starts(session, tenant, name)
    members: list[Member] = []
    for c in comps:
        cycles, values = readings[(c.asset_id, c.id)]
        lives = starts.get((c.asset_id, c.id), [])
        if not lives:
            members.append(Member(c.asset_id, c.id, c.model, cycles, values))
            continue
        # each life its own path: a renewal's cycles open its life (app.services.life_records)
        for life in range(1, len(lives) + 2):
            lo = -math.inf if life == 1 else lives[life - 2]
            hi = lives[life - 1] if life - 1 < len(lives) else math.inf
            picked = [i for i, x in enumerate(cycles) if lo <= x < hi]
            members.append(Member(c.asset_id, c.id, c.model, [cycles[i] for i in picked],
                                  [values[i] for i in picked], life, True))
    return members


def _renewal_starts(session: Session, tenant: str, name: str) -> dict[tuple[str, str], list[float]]:
    """(asset, component) → the cycles each later life starts at, for the fleet's renewed components."""
    rows = session.execute(
        select(LifeRecord.asset_id, LifeRecord.component_id, LifeRecord.cycles)
        .join(Component, and_(Component.asset_id == LifeRecord.asset_id, Component.id == LifeRecord.component_id))
        .join(Asset, Asset.id == LifeRecord.asset_id)
        .where(Asset.tenant == tenant, Component.fleet == name, LifeRecord.kind == "renewal")
        .order_by(LifeRecord.id)).all()
    out: dict[tuple[str, str], list[float]] = {}
    for r in rows:
        out.setdefault((r.asset_id, r.component_id), []).append(float(r.cycles))
    return out


def unusable_fleet(message: str) -> Invalid:
    """The 422 of a fleet with too few usable components; the detail is the engine's reason."""
    return Invalid(message, errors=[{"loc": ["path", "name"], "msg": message}])


def _check_enough(members: Sequence[Member], settings: FleetSettings) -> None:
    """Refuse up front (422) a background fit that cannot have enough usable members.

    Only the reading counts are checked here; a member whose own fit fails
    (its crack does not grow, say) is found by the fit itself, which then fails.
    """
    enough = [m for m in members if len(m.cycles) >= settings.min_measurements]
    if len(enough) < MIN_COMPONENTS:
        short = "; ".join(f"{m.key}: {len(m.cycles)} measurements" for m in members
                          if len(m.cycles) < settings.min_measurements)
        raise unusable_fleet(f"the fleet has {len(enough)} component(s) with at least "
                             f"{settings.min_measurements} measurements, at least {MIN_COMPONENTS} "
                             f"are needed" + (f" ({short})" if short else ""))


def scored_count(members: Sequence[Member], settings: FleetSettings) -> int:
    """Members the fit's check will track: those with enough readings, at most ``max_scored_components``
    (none without ``cross_check``)."""
    if not settings.cross_check:
        return 0
    usable = sum(1 for m in members if len(m.cycles) >= settings.min_measurements)
    return min(usable, settings.max_scored_components)


def fits_in_the_request(members: Sequence[Member], settings: FleetSettings) -> bool:
    """Whether a fit is small enough to run in the request: at most ``FLEET_FIT_SYNC_MAX_MEASUREMENTS``
    readings, and readings × scored members at most ``FLEET_FIT_SYNC_MAX_WORK`` (docs/security.md)."""
    limits = get_settings()
    readings = sum(len(m.cycles) for m in members)
    return (readings <= limits.fleet_fit_sync_max_measurements
            and readings * scored_count(members, settings) <= limits.fleet_fit_sync_max_work)


def start_fit(session: Session, factory: sessionmaker[Session], tenant: str, name: str,
              settings: FleetSettings, *, wait: bool = True) -> FleetFitRecord:
    """Fit the fleet ``name`` now, or start the fit in the background (status ``running``).

    Raises NotFound for a fleet without components and Invalid (422) when the
    fleet is too small; neither stores anything.
    """
    members = gather_members(session, tenant, name)
    session.rollback()  # end the read transaction before the (long) computation
    total = sum(len(m.cycles) for m in members)
    background = not wait or not fits_in_the_request(members, settings)
    row = FleetFitRecord(
        id=str(uuid.uuid4()), tenant=tenant, fleet=name, status="running", created_at=utcnow(),
        settings=settings.model_dump(mode="json"), members=[m.provenance() for m in members],
        n_components=len(members), n_measurements=total,
    )
    if background:
        _check_enough(members, settings)
        _store(session, row)
        threading.Thread(target=_run_in_background, args=(factory, row.id, members, settings),
                         name=f"fleet-fit-{row.id[:8]}", daemon=True).start()
        return row
    try:
        fit = fit_fleet([m.history() for m in members], settings).to_dict()
    except FleetTooSmall as exc:  # anything else is the engine's failure: a 500, logged
        raise unusable_fleet(str(exc)) from exc
    _succeed(row, fit)
    _store(session, row)
    return row


def _store(session: Session, row: FleetFitRecord) -> None:
    with sqlite_write_turn(session):
        session.add(row)
        session.commit()


def _succeed(row: FleetFitRecord, fit: dict[str, Any]) -> None:
    row.status, row.result, row.finished_at = "succeeded", fit, utcnow()
    row.n_components, row.n_measurements = int(fit["n_components"]), int(fit["n_measurements"])


def _run_in_background(factory: sessionmaker[Session], fit_id: str, members: Sequence[Member],
                       settings: FleetSettings) -> None:
    """The body of a background fit: compute, then write the result or the failure to the row."""
    values: dict[str, Any]
    try:
        fit = fit_fleet([m.history() for m in members], settings).to_dict()
        values = {"status": "succeeded", "result": fit, "n_components": int(fit["n_components"]),
                  "n_measurements": int(fit["n_measurements"])}
    except FleetTooSmall as exc:
        values = {"status": "failed", "error": str(exc)}
    except Exception:  # noqa: BLE001 - every failure is reported on the row; internals only in the log
        log.exception("fleet fit %s failed", fit_id)
        values = {"status": "failed", "error": UNEXPECTED_ERROR}
    try:
        with factory() as session, sqlite_write_turn(session):
            session.execute(update(FleetFitRecord).where(FleetFitRecord.id == fit_id)
                            .values(finished_at=utcnow(), **values))
            session.commit()
    except Exception:  # noqa: BLE001 - a thread has nobody to raise to
        log.exception("could not store the outcome of fleet fit %s", fit_id)


def effective_status(row: FleetFitRecord, now: datetime | None = None) -> tuple[str, str | None]:
    """(status, error) as reported: a ``running`` fit older than :data:`STALE_AFTER` has failed."""
    now = now or utcnow()
    if row.status == "running" and now - row.created_at > STALE_AFTER:
        return "failed", STALE_ERROR
    return row.status, row.error


def get_fit(session: Session, tenant: str, name: str, fit_id: str) -> FleetFitRecord:
    """The tenant's fit of fleet ``name``, or NotFound (another tenant's or fleet's id is not found either)."""
    row = tenant_row(session, FleetFitRecord, tenant, fit_id)
    if row is None or row.fleet != name:
        raise NotFound(f"fleet {name!r} has no fit {fit_id!r}")
    return row


def latest_succeeded(session: Session, tenant: str, name: str) -> FleetFitRecord | None:
    """The tenant's most recent succeeded fit of fleet ``name``, or None."""
    return session.scalars(
        select(FleetFitRecord)
        .where(FleetFitRecord.tenant == tenant, FleetFitRecord.fleet == name,
               FleetFitRecord.status == "succeeded")
        .order_by(FleetFitRecord.finished_at.desc(), FleetFitRecord.created_at.desc())
        .limit(1)
    ).first()


def latest_prior(session: Session, tenant: str, name: str) -> FleetFitRecord:
    row = latest_succeeded(session, tenant, name)
    if row is None:
        raise NotFound(f"fleet {name!r} has no succeeded prior fit")
    return row


@dataclass(frozen=True)
class FleetCounts:
    name: str
    n_assets: int = 0
    n_components: int = 0
    n_measurements: int = 0
    latest_fit: tuple[str, datetime | None] | None = None


def fleet_known(session: Session, tenant: str, name: str) -> bool:
    """Whether the tenant has a fleet ``name``: a component carries the label, or it was fitted before
    (the fleets :func:`list_fleets` lists)."""
    labelled = select(Component.id).join(Asset, Asset.id == Component.asset_id).where(
        Asset.tenant == tenant, Component.fleet == name).limit(1)
    fitted = select(FleetFitRecord.id).where(FleetFitRecord.tenant == tenant, FleetFitRecord.fleet == name).limit(1)
    return session.scalar(labelled) is not None or session.scalar(fitted) is not None


def list_fleets(session: Session, tenant: str, limit: int, offset: int) -> tuple[list[FleetCounts], int]:
    """The tenant's fleets (labels in use, or fitted before), by name, with member counts."""
    members = {
        r.fleet: r for r in session.execute(
            select(Component.fleet, func.count(func.distinct(Component.asset_id)).label("n_assets"),
                   func.count().label("n_components"))
            .join(Asset, Asset.id == Component.asset_id)
            .where(Asset.tenant == tenant, Component.fleet.is_not(None))
            .group_by(Component.fleet))
    }
    readings = dict(session.execute(  # the live records: a component's snapshot may hold fewer
        select(Component.fleet, func.count())
        .select_from(Measurement)
        .join(Component, and_(Component.asset_id == Measurement.asset_id, Component.id == Measurement.component_id))
        .join(Asset, Asset.id == Component.asset_id)
        .where(Asset.tenant == tenant, Component.fleet.is_not(None), Measurement.retracted_at.is_(None))
        .group_by(Component.fleet)).all())
    fitted = set(session.scalars(select(FleetFitRecord.fleet).where(FleetFitRecord.tenant == tenant)
                                 .distinct()))
    names = sorted(set(members) | fitted)
    page = names[offset:offset + limit]
    latest = _latest_fits(session, tenant, page)
    out = []
    for name in page:
        r = members.get(name)
        counts = ((int(r.n_assets), int(r.n_components), int(readings.get(name, 0))) if r is not None
                  else (0, 0, 0))
        out.append(FleetCounts(name, *counts, latest_fit=latest.get(name)))
    return out, len(names)


def _latest_fits(session: Session, tenant: str, names: Sequence[str]) -> dict[str, tuple[str, datetime | None]]:
    if not names:
        return {}
    newest = (select(FleetFitRecord.fleet, func.max(FleetFitRecord.finished_at).label("finished_at"))
              .where(FleetFitRecord.tenant == tenant, FleetFitRecord.status == "succeeded",
                     FleetFitRecord.fleet.in_(names))
              .group_by(FleetFitRecord.fleet).subquery())
    rows = session.execute(
        select(FleetFitRecord.fleet, FleetFitRecord.id, FleetFitRecord.finished_at)
        .join(newest, and_(newest.c.fleet == FleetFitRecord.fleet,
                           newest.c.finished_at == FleetFitRecord.finished_at))
        .where(FleetFitRecord.tenant == tenant, FleetFitRecord.status == "succeeded")
        .order_by(FleetFitRecord.created_at)
    ).all()
    return {r.fleet: (r.id, r.finished_at) for r in rows}


def fit_location(row: FleetFitRecord) -> str:
    """The fit's address in the API (its ``Location``)."""
    return f"/v1/fleets/{row.fleet}/prior/fits/{row.id}"


def fit_public(row: FleetFitRecord) -> FleetFitPublic:
    """The fit resource: provenance and status, and the stored result once it succeeded."""
    state, error = effective_status(row)
    body: dict[str, Any] = {
        "id": row.id, "fleet": row.fleet, "status": state, "created_at": row.created_at,
        "finished_at": row.finished_at, "settings": row.settings, "members": row.members,
        "n_components": row.n_components, "n_measurements": row.n_measurements, "error": error,
        "coverage_warn_below": COVERAGE_WARN,
    }
    if state == "succeeded" and row.result is not None:
        body = {**row.result, **body}
    return FleetFitPublic.model_validate(body)
