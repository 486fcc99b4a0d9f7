"""Property-based conformance of the API to its own OpenAPI document (schemathesis).

Every operation is called with generated requests (JSON, and NDJSON for the
measurements stream, one generated MeasurementIn per line) against a migrated
temporary database, with a valid API key (schemathesis also tries invalid
ones and expects 401). Responses must never be 5xx and must match the
documented status codes, content types, headers and schemas. Kept small (a
few derandomised examples per operation) so the suite stays fast and the run
is the same every time.

Three phases run (:data:`PHASES`): the document's examples; the coverage phase, which sends
each bounded number at its bounds and just past them (1e12 cycles and one more, a length of
1 µm and less, a seq of 2^63 − 1 and 2^63 ...), values of the wrong type (a string or a
boolean for a number) and missing or extra fields, expecting a 422 for each invalid one; and
random fuzzing, valid and invalid data alike.

One check is relaxed for the create operations: JSON Schema cannot say "these
four probabilities sum to 1" or "this matrix is reciprocal" (or "this fleet has
at least three usable members"), so a body can match the schema and still be
rightly refused with 422; nor "this asset exists" for an alert rule, nor "the operator allows
this host" for a webhook (WEBHOOK_ALLOWED_HOSTS), nor "exactly one of the two load kinds, and the
one this component's geometry takes" or "only the last block open-ended" for a load record or a
forecast's duty (SPEC §7). (Seeds bounded by 2^63 − 1 are also generated just
past the bound, where JSON Schema's floating-point numbers cannot tell them apart.)
"""

from __future__ import annotations

import json
import os
import threading
from typing import Any

import pytest
import schemathesis
from fastapi import FastAPI
from hypothesis import HealthCheck, settings
from schemathesis.checks import positive_data_acceptance
from schemathesis.config import SchemathesisConfig

from app.main import create_app
from tests.helpers import clear_caches

#: property-based over every operation: 27 s of CPU in all, a few seconds for the longest operations
pytestmark = pytest.mark.slow

KEY = "k-fuzz"
#: The phases each operation goes through, valid and invalid data alike (the module docstring).
PHASES = SchemathesisConfig.from_dict({
    "phases": {"examples": {"enabled": True}, "coverage": {"enabled": True}, "fuzzing": {"enabled": True},
               "stateful": {"enabled": False}},
    "generation": {"mode": "all"},
})


def _load_schema() -> tuple[FastAPI, schemathesis.BaseSchema]:
    """The app and its schema, loaded at collection with the webhook delivery thread off.

    The loader keeps a client with the app's lifespan open for the whole session, on the default
    database (no test's fixture applies yet). A delivery thread started there would poll that
    unmigrated database every second and log a traceback each time, and on Python 3.11 formatting a
    traceback parses source with ``ast`` in that thread while hypothesis parses source in the main
    one, which can fail collection with "AST constructor recursion depth mismatch"."""
    before = os.environ.get("WEBHOOK_DELIVERY")
    os.environ["WEBHOOK_DELIVERY"] = "false"
    clear_caches()
    try:
        app = create_app()
        return app, schemathesis.openapi.from_asgi("/openapi.json", app, config=PHASES)
    finally:
        if before is None:
            del os.environ["WEBHOOK_DELIVERY"]
        else:
            os.environ["WEBHOOK_DELIVERY"] = before
        clear_caches()


@schemathesis.serializer("application/x-ndjson")
def _one_measurement_per_line(ctx: schemathesis.SerializationContext, value: Any) -> bytes:
    """The measurements route's NDJSON body: its schema describes one line (a MeasurementIn)."""
    return (json.dumps(value) + "\n").encode()


APP, schema = _load_schema()
SEMANTIC_BODIES = {("POST", "/v1/systems"), ("PUT", "/v1/systems/{system_id}"), ("POST", "/v1/systems/import"),
                   ("POST", "/v1/assets"),
                   ("POST", "/v1/fleets/{name}/prior"), ("POST", "/v1/alert-rules"), ("POST", "/v1/webhooks"),
                   ("POST", "/v1/assets/{asset_id}/loads"), ("PATCH", "/v1/assets/{asset_id}/loads/{record_id}"),
                   ("POST", "/v1/assets/{asset_id}/forecasts")}


@pytest.fixture(autouse=True)
def _keyed_fresh_database(database_url, monkeypatch):
    monkeypatch.setenv("PHM_API_KEYS", f"fuzz:{KEY}")
    clear_caches()
    yield


def test_loading_the_schema_leaves_no_delivery_thread_running():
    """The loader's lifespan stays open all session; no thread of it may poll the default database."""
    assert "webhook-delivery" not in [t.name for t in threading.enumerate()]


@schema.parametrize()
@settings(max_examples=8, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
def test_operations_conform_to_the_schema(case):
    excluded = [positive_data_acceptance] if (case.method.upper(), case.path) in SEMANTIC_BODIES else []
    case.call_and_validate(headers={"Authorization": f"Bearer {KEY}"}, excluded_checks=excluded)


def test_the_document_states_the_bounds_the_coverage_phase_probes():
    """The bounds are in the OpenAPI document (so the coverage phase sends values at them and past them)."""
    from app.estimation import bounds

    schemas = APP.openapi()["components"]["schemas"]

    def bounds_of(schema: dict) -> tuple:
        branch = next((s for s in schema.get("anyOf", [schema]) if s.get("type") in ("number", "integer")), schema)
        return branch.get("minimum", branch.get("exclusiveMinimum")), branch.get("maximum")

    measurement = schemas["MeasurementIn"]["properties"]
    assert bounds_of(measurement["cycles"]) == (0, bounds.MAX_CYCLES)
    assert bounds_of(measurement["sigma_m"]) == (bounds.MIN_NOISE_M, bounds.MAX_NOISE_M)
    assert bounds_of(schemas["GeometryConfig"]["properties"]["width_m"]) == (bounds.MIN_LENGTH_M, bounds.MAX_LENGTH_M)
    assert bounds_of(schemas["NormalPrior"]["properties"]["sd"]) == (0, bounds.MAX_PARIS_SD)
    retract = APP.openapi()["paths"]["/v1/assets/{asset_id}/measurements/{seq}"]["delete"]["parameters"]
    assert bounds_of(next(p for p in retract if p["name"] == "seq")["schema"]) == (1, 2**63 - 1)
