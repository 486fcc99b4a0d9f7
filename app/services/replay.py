"""Replay: every tracker of an asset rebuilt from the stored records (``POST /replay``).

The records are an asset's truth; its trackers are what the engine made of them. Applying the
live ones again in their order (``seq``), each with the treatment it was applied with
(app.estimation.guard), to fresh trackers built from the components' configuration and seed
gives every tracker bit for bit (on one platform), with its history and the alert events it
raised (derived again by app.services.alert_deriver).

A replay is one change to its asset (app.services.write_unit): its transaction stores the rebuilt
snapshots, replaces the asset's history and bumps its version, so every worker's cached trackers
of the asset are stale from then on and the next request reads the rebuilt ones.
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy.engine import Engine

from app.db import asset_reads
from app.estimation import Estimator
from app.services import write_unit
from app.services.locks import COMPUTE_TURN
from app.services.rebuild import apply_record, fresh_estimator
from app.services.write_unit import Applied, Unit


def replay(engine: Engine, tenant: str, asset_id: str) -> dict[str, Estimator]:
    """Rebuild every component's tracker from its configuration and the stored records."""
    trackers: dict[str, Estimator] = write_unit.run(engine, tenant, asset_id, Replay())
    return trackers


@dataclass
class Replay:
    """Every component rebuilt from its first record, as a change."""

    reads_trackers = False

    def from_cache(self, trackers: dict[str, Estimator]) -> bool:
        return False

    def apply(self, unit: Unit) -> Applied:
        conn = unit.read()
        trackers = {c.id: fresh_estimator(c) for c in asset_reads.components(conn, unit.asset_id)}
        unit.begin(rebuild_from=dict.fromkeys(trackers, 0))
        for m in asset_reads.log(conn, unit.asset_id):
            est = trackers[m.component_id]
            with COMPUTE_TURN:
                apply_record(est, m)
                unit.step(m.component_id, est, m.treatment, m.seq, m.cycles, m.received_at)
        return Applied(trackers, rebuilt=trackers, retracted=unit.retracted,
                       head=asset_reads.last_seq(conn, unit.asset_id))
