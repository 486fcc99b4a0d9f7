"""Rebuilding a component's tracker from its stored raw measurements (SPEC §5 sessions).

The raw measurements are an asset's truth; a tracker is what the engine makes of them.
Replaying them — each with the treatment it was applied with (app.estimation.guard) — from
the component's configuration and seed gives the tracker bit for bit. Three things replay:
``POST /replay`` (every component, app.services.replay), a retraction or correction (one
component, app.services.corrections) and a stored snapshot that cannot be read (one
component, :func:`heal`, called when trackers are loaded).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from typing import Any, Protocol

from sqlalchemy import select, update
from sqlalchemy.engine import Connection

from app.db.models import Component, ComponentParameters, Measurement
from app.db.session import write_turn
from app.estimation import Estimator
from app.estimation.serialization import snapshot_digest
from app.observability import SESSIONS_REBUILT

logger = logging.getLogger("app.services.rebuild")


class StoredReading(Protocol):
    cycles: float
    value: float
    sigma_m: float | None
    treatment: str


def fresh_estimator(component: Any) -> Estimator:
    """A component's tracker before any measurement, from its stored configuration and seed."""
    return Estimator.create(model=component.model, estimator=component.estimator, n_particles=component.n_particles,
                            disturbance_scale=component.disturbance_scale, seed=component.seed)


def replay_readings(est: Estimator, readings: Iterable[StoredReading]) -> Estimator:
    """Apply stored readings to ``est`` in order, each as it was applied (its treatment); no checks."""
    for m in readings:
        est.update(m.cycles, m.value, sigma_m=m.sigma_m, treatment=m.treatment)
    return est


_COMPONENTS, _MEASUREMENTS, _PARAMETERS = Component.__table__, Measurement.__table__, ComponentParameters.__table__


def heal(conn: Connection, asset_id: str, component_id: str, error: Exception) -> Estimator:
    """The tracker of a component whose stored snapshot cannot be read, rebuilt and written back.

    Logged as a WARNING (asset, component and the reason, never the blob) and counted in
    ``resonance_sessions_rebuilt_total``. The snapshot is written back in its own short
    transaction, only while the component still holds the unreadable one and its count of
    measurements, so a writer that stored a good one meanwhile is never overwritten.
    """
    SESSIONS_REBUILT.inc()
    logger.warning("stored session of asset %s component %s cannot be read (%s); rebuilding it from "
                   "its measurements", asset_id, component_id, error)
    row = conn.execute(select(_COMPONENTS).where(_COMPONENTS.c.asset_id == asset_id,
                                                 _COMPONENTS.c.id == component_id)).one()
    readings = conn.execute(
        select(_MEASUREMENTS.c.cycles, _MEASUREMENTS.c.value, _MEASUREMENTS.c.sigma_m, _MEASUREMENTS.c.treatment)
        .where(_MEASUREMENTS.c.asset_id == asset_id, _MEASUREMENTS.c.component_id == component_id,
               _MEASUREMENTS.c.retracted_at.is_(None))
        .order_by(_MEASUREMENTS.c.seq)).all()
    est = replay_readings(fresh_estimator(row), readings)
    if est.updates != row.n_measurements:
        # the stored count and the stored readings disagree: answer from the readings, write nothing
        logger.warning("asset %s component %s: %d stored readings against a count of %d; the rebuilt "
                       "session is used but not stored", asset_id, component_id, est.updates, row.n_measurements)
        return est
    _write_back(conn, asset_id, component_id, row.state, est)
    return est


def _write_back(conn: Connection, asset_id: str, component_id: str, unreadable: bytes, est: Estimator) -> None:
    parameters = est.parameters_bytes()
    engine = conn.engine
    with write_turn(engine), engine.begin() as tx:
        done = tx.execute(update(_COMPONENTS)
                          .where(_COMPONENTS.c.asset_id == asset_id, _COMPONENTS.c.id == component_id,
                                 _COMPONENTS.c.state == unreadable,
                                 _COMPONENTS.c.n_measurements == est.updates)
                          .values(state=est.to_bytes(detach_parameters=True))).rowcount
        if done != 1:
            return
        values = {"digest": snapshot_digest(parameters), "snapshot": parameters}
        if tx.execute(update(_PARAMETERS).where(_PARAMETERS.c.asset_id == asset_id,
                                                _PARAMETERS.c.component_id == component_id)
                      .values(**values)).rowcount == 0:
            tx.execute(_PARAMETERS.insert().values(asset_id=asset_id, component_id=component_id, **values))
