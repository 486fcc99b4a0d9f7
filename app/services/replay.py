"""Replay: every session of an asset rebuilt from the stored records (``POST /replay``).

The records are an asset's truth; its sessions are what the engine made of them. Applying the
live ones again in their order (``seq``), each with the treatment it was applied with
(app.estimation.guard), to fresh sessions built from the components' configuration and seed
gives every session bit for bit (on one platform), with its history and the alert events it
raised (derived again by app.services.alert_deriver).

A replay is one change to its asset (app.services.write_unit): its transaction stores the rebuilt
snapshots, replaces the asset's history and bumps its version, so every worker's cached sessions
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
    """Rebuild every component's session from its configuration and the stored records."""
    sessions: dict[str, Estimator] = write_unit.run(engine, tenant, asset_id, Replay())
    return sessions


@dataclass
class Replay:
    """Every component rebuilt from its first record, as a change."""

    reads_sessions = False

    def from_cache(self, sessions: dict[str, Estimator]) -> bool:
        return False

    def prepare(self, start: Start) -> dict[str, int]:
        """Fresh sessions of every component, and the asset's records; every component rebuilds from its first."""
        conn = _reader(start)
        self._sessions = {c.id: fresh_estimator(c) for c in asset_reads.components(conn, start.asset_id)}
        attach_loads(self._sessions, asset_reads.loads(conn, start.asset_id))
        self._records = asset_reads.log(conn, start.asset_id)
        return dict.fromkeys(self._sessions, 0)

    def steps(self, start: Start) -> Generator[Step, None, None]:
        for m in self._records:
            est = self._sessions[m.component_id]
            with COMPUTE_TURN:
                yield step_of(est, m, apply_record(est, m))

    def applied(self, start: Start) -> Applied:
        return Applied(self._sessions, rebuilt=self._sessions, retracted=start.retracted,
                       head=asset_reads.last_seq(_reader(start), start.asset_id))

    def committed(self, result: dict[str, Estimator]) -> None:
        pass


def _reader(start: Start) -> Connection:
    """The change's read transaction (it never starts from the cache: ``reads_sessions`` is False)."""
    if start.conn is None:
        raise RuntimeError("this change reads the asset and never starts from the cache")
    return start.conn
