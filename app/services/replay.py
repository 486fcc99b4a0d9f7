"""Replay: every tracker of an asset rebuilt from the stored raw measurements (``POST /replay``).

The raw measurements are an asset's truth; its trackers are what the engine made of
them. Applying those not retracted again in their order (``seq``), each with the treatment it was
applied with (app.estimation.guard), to fresh trackers built from the components'
configuration and seed gives every tracker bit for bit, with its history and the
alert events it raised (re-derived by :class:`app.services.alerts.Deriver`).

One transaction stores the rebuilt snapshots, replaces the asset's history and
bumps its version, so every worker's cached trackers of the asset are stale from
then on and the next request reads the rebuilt ones.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import Delete, delete, insert, select, update
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import Asset, HistoryEntry, Measurement
from app.db.session import sqlite_write_turn
from app.estimation import Estimator
from app.services import alerts
from app.services.assets import get_asset
from app.services.locks import ASSET_LOCKS
from app.services.measurements import history_summary, note_degenerate
from app.services.rebuild import fresh_estimator
from app.services.tracker_store import store_snapshot, tracker_cache


def replayed_step(asset_id: str, component_id: str, est: Estimator, treatment: str, seq: int, cycles: float,
                  received_at: datetime, deriver: alerts.Deriver | None) -> dict[str, Any]:
    """What follows a replayed update of ``est``: a degenerate cloud noted, the alert rules
    evaluated on the new state (``deriver``), and the measurement's history row, returned."""
    state = est.state()
    if state["degenerate"]:
        note_degenerate(asset_id, component_id, cycles)
    if deriver is not None:
        deriver.observe(component_id, est, state, treatment, seq, cycles, received_at)
    return {"asset_id": asset_id, "component_id": component_id, "seq": seq, "cycles": cycles,
            "summary": history_summary(state, treatment)}


def rewrite_history(session: Session, stale: Delete, history: list[dict[str, Any]],
                    deriver: alerts.Deriver) -> list[str]:
    """Inside the write turn of a rebuild: delete the history rows it recomputed (``stale``), insert
    the new ones and write the alert events it derived again; the new events' ids."""
    session.execute(stale)
    if history:
        session.execute(insert(HistoryEntry), history)
    return deriver.write()


def replay(factory: sessionmaker[Session], tenant: str, asset_id: str) -> dict[str, Estimator]:
    """Rebuild every component's tracker from its configuration and the stored raw measurements."""
    cache = tracker_cache()
    with ASSET_LOCKS.hold(asset_id), factory() as session:
        asset = get_asset(session, tenant, asset_id)
        trackers = {c.id: fresh_estimator(c) for c in asset.components}
        stored = session.scalars(
            select(Measurement).where(Measurement.asset_id == asset_id, Measurement.retracted_at.is_(None))
            .order_by(Measurement.seq)
        ).all()
        history = []
        deriver = alerts.Deriver(session, tenant, asset_id, {c.id: c.fleet for c in asset.components}, 0)
        for m in stored:
            est = trackers[m.component_id]
            est.update(m.cycles, m.value, sigma_m=m.sigma_m, treatment=m.treatment)
            history.append(replayed_step(asset_id, m.component_id, est, m.treatment, m.seq, m.cycles,
                                         m.received_at, deriver))
        try:
            with session.no_autoflush:  # snapshots made before the write turn, written inside it
                for comp in asset.components:
                    store_snapshot(comp, trackers[comp.id])
            with sqlite_write_turn(session):
                session.execute(update(Asset).where(Asset.id == asset_id)
                                .values(version=Asset.version + 1))
                new_events = rewrite_history(
                    session, delete(HistoryEntry).where(HistoryEntry.asset_id == asset_id), history, deriver)
                session.commit()
        except BaseException:
            session.rollback()
            raise
        finally:
            cache.drop(asset_id)
            alerts.forget(tenant, asset_id)
        if new_events:
            alerts.wake_delivery()
        return trackers
