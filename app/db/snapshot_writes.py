"""A snapshot written outside a change: after every SNAPSHOT_EVERY records, on a timer, at eviction
and at shutdown, or when a session was rebuilt (docs/sessions.md, "Persistence").

Such a snapshot is written in a transaction of its own (the group committer's: it shares the
fsync of the changes committing at that moment) and only over an older one: the stored
snapshot's ``snapshot_seq`` must be lower than the new one's. A change that rewrites a
component's log before its head (a retraction, a correction, a replay) stores its rebuilt
snapshot at the asset's last record in its own transaction, so a snapshot made before it, from
what the log said then, can never land over it. The parameter row is written only with the
state it belongs to.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from sqlalchemy import bindparam, true, update
from sqlalchemy.engine import Dialect, Engine

from app.db.asset_writes import ComponentSnapshot, parameter_values, snapshot_update, snapshot_values, statements
from app.db.driver import DriverStatement
from app.db.models import Component, table_of
from app.db.session import committer_for

_COMPONENTS = table_of(Component)


@lru_cache(maxsize=16)
def _statements(dialect: Dialect) -> tuple[DriverStatement, DriverStatement, DriverStatement]:
    mine = (_COMPONENTS.c.asset_id == bindparam("b_asset"),)
    newer = DriverStatement(snapshot_update(*mine, _COMPONENTS.c.snapshot_seq < bindparam("b_seq")), dialect)
    replacing = DriverStatement(snapshot_update(*mine, _COMPONENTS.c.snapshot_seq <= bindparam("b_seq"),
                                                _COMPONENTS.c.state == bindparam("b_old")), dialect)
    flag = DriverStatement(update(_COMPONENTS).where(_COMPONENTS.c.asset_id == bindparam("b_asset"),
                                                     _COMPONENTS.c.id == bindparam("b_id"))
                           .values(rebuilt_on_other_platform=true()), dialect)
    return newer, replacing, flag


def store_snapshot(engine: Engine, asset_id: str, snapshot: ComponentSnapshot, replacing: bytes | None = None,
                   other_platform: bool = False) -> bool:
    """Store ``snapshot`` in a transaction of its own if the stored one is older; whether it was stored.

    ``replacing`` is the stored state a rebuild replaces (an unreadable snapshot, or one from
    another platform): the new one then goes over it even at the same record, and only while it
    is still there. ``other_platform`` marks the component ``rebuilt_on_other_platform``.
    """
    newer, over, flag = _statements(engine.dialect)
    values = snapshot_values(asset_id, snapshot)
    if replacing is not None:
        values["b_old"] = replacing
    state = (over if replacing is not None else newer).parameters(values)
    parameters = (statements(engine.dialect).save_parameters.parameters(parameter_values(asset_id, snapshot))
                  if snapshot.parameters is not None else None)
    marked = flag.parameters({"b_asset": asset_id, "b_id": snapshot.component_id}) if other_platform else None

    def job(cursor: Any) -> bool:
        stored = (over if replacing is not None else newer).run(cursor, state) == 1
        if stored and parameters is not None:
            statements(engine.dialect).save_parameters.run(cursor, parameters)
        if marked is not None:
            flag.run(cursor, marked)
        return stored

    return committer_for(engine).submit(job)
