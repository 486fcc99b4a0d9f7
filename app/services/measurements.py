"""Applying measurements to the components' sessions, durably and exactly once (SPEC §5).

A batch is one change to its asset: :class:`app.services.ingest.Ingest`, run by the write unit
(app.services.write_unit), which commits the raw readings with their history rows and alert
events, or nothing.
"""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy.engine import Engine

from app.db.models import Measurement
from app.schemas.measurements import MeasurementIn, MeasurementPublic
from app.services import write_unit
from app.services.ingest import BatchResult, Ingest, Outcome

__all__ = ["BatchResult", "Outcome", "apply_measurements", "measurement_public"]


def apply_measurements(engine: Engine, tenant: str, asset_id: str, items: Sequence[MeasurementIn]) -> BatchResult:
    """Apply a batch all-or-nothing; raises NotFound, Invalid or Conflict without storing anything.

    An error about one item carries its index in ``items`` (``ServiceError.item``) and field
    locations relative to it; the web layer says where the items were in the request.
    """
    result: BatchResult = write_unit.run(engine, tenant, asset_id, Ingest(items))
    return result


def measurement_public(r: Measurement) -> MeasurementPublic:
    """A stored reading as the API answers it (its ``life`` is the caller's to set)."""
    return MeasurementPublic(seq=r.seq, component=r.component_id, cycles=r.cycles, value=r.value,
                             sigma_m=r.sigma_m, id=r.client_id, timestamp=r.timestamp,
                             received_at=r.received_at, treatment=r.treatment, retracted_at=r.retracted_at)
