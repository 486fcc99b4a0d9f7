"""Life records merged into an asset's log (SPEC §8; app.db.asset_reads.merged)."""

from __future__ import annotations

from datetime import datetime, timezone
from types import SimpleNamespace as Row

from app.db.asset_reads import LifeEntry, merged

AT = datetime(2026, 1, 1, tzinfo=timezone.utc)


def _reading(seq: int, component: str, cycles: float) -> Row:
    return Row(seq=seq, component_id=component, cycles=cycles)


def _record(rid: int, component: str, after: float | None) -> Row:
    return Row(id=rid, component_id=component, after_cycles=after, cycles=after or 0.0, created_at=AT)


def test_a_record_follows_the_last_reading_of_its_component_at_or_before_its_place():
    readings = [_reading(1, "a", 100.0), _reading(2, "b", 100.0), _reading(3, "a", 200.0),
                _reading(4, "b", 200.0), _reading(5, "a", 300.0)]
    records = [_record(7, "a", 200.0), _record(8, "a", None), _record(9, "a", 250.0), _record(10, "b", 150.0)]
    log = merged(readings, records)
    order = [("life", e.record.id, e.seq) if isinstance(e, LifeEntry) else ("reading", e.seq) for e in log]
    assert order == [("life", 8, 0), ("reading", 1), ("reading", 2), ("life", 10, 2), ("reading", 3),
                     ("life", 7, 3), ("life", 9, 3), ("reading", 4), ("reading", 5)]


def test_without_records_the_log_is_the_readings():
    readings = [_reading(1, "a", 100.0), _reading(2, "a", 200.0)]
    assert merged(readings, []) == readings
