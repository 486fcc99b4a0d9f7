"""ORM tables (SPEC §5 storage), one module per topic. The schema is owned by the Alembic migrations
in ``migrations/``; these classes must stay in step with them (a test compares the migrated schema
with this metadata). Importing this package registers every table on ``Base.metadata`` and gives
every model by its name (``from app.db.models import Asset``)."""

# isort: skip_file
# in the order the tables were declared in one module before, so Base.metadata lists them as it did
from app.db.models.columns import table_of, utcnow
from app.db.models.systems import System, SystemRevision
from app.db.models.assets import Asset, Component, ComponentParameters, StoredFigures
from app.db.models.records import HistoryEntry, LifeRecord, LoadRecord, Measurement, MeasurementChange
from app.db.models.fleets import FleetFitRecord
from app.db.models.alerts import AlertConfig, AlertEvent, AlertRule, Webhook, WebhookDelivery

__all__ = ["AlertConfig", "AlertEvent", "AlertRule", "Asset", "Component", "ComponentParameters",
           "FleetFitRecord", "HistoryEntry", "LifeRecord", "LoadRecord", "Measurement", "MeasurementChange",
           "StoredFigures", "System", "SystemRevision", "Webhook", "WebhookDelivery", "table_of", "utcnow"]
