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

from collections.abc import Generator
from dataclasses import dataclass

from sqlalchemy.engine import Connection, Engine

from app.db import asset_reads
from app.estimation import Estimator
from app.services import write_unit
from app.services.locks import COMPUTE_TURN
from app.services.participants import Step
from app.services.rebuild import apply_record, attach_loads, fresh_estimator, step_of
from app.services.write_unit import Applied, Start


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

    def prepare(self, start: Start) -> dict[str, int]:
        """Fresh trackers of every component, and the asset's records; every component rebuilds from its first."""
        conn = _reader(start)
        self._trackers = {c.id: fresh_estimator(c) for c in asset_reads.components(conn, start.asset_id)}
        attach_loads(self._trackers, asset_reads.loads(conn, start.asset_id))
        self._records = asset_reads.log(conn, start.asset_id)
        return dict.fromkeys(self._trackers, 0)

    def steps(self, start: Start) -> Generator[Step, None, None]:
        for m in self._records:
            est = self._trackers[m.component_id]
            with COMPUTE_TURN:
                yield step_of(est, m, apply_record(est, m))

    def applied(self, start: Start) -> Applied:
        return Applied(self._trackers, rebuilt=self._trackers, retracted=start.retracted,
                       head=asset_reads.last_seq(_reader(start), start.asset_id))

    def committed(self, result: dict[str, Estimator]) -> None:
        pass


def _reader(start: Start) -> Connection:
    """The change's read transaction (it never starts from the cache: ``reads_trackers`` is False)."""
    if start.conn is None:
        raise RuntimeError("this change reads the asset and never starts from the cache")
    return start.conn
