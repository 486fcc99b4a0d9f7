"""Property-based conformance of the API to its own OpenAPI document (schemathesis).

Every operation is called with generated requests (JSON, and NDJSON for the
measurements stream, one generated MeasurementIn per line) against a migrated
temporary database, with a valid API key (schemathesis also tries invalid
ones and expects 401). Responses must never be 5xx and must match the
documented status codes, content types, headers and schemas. Kept small (a
few derandomised examples per operation) so the suite stays fast and the run
is the same every time.

One check is relaxed for the create operations: JSON Schema cannot say "these
four probabilities sum to 1" or "this matrix is reciprocal" (or "this fleet has
at least three usable members"), so a body can match the schema and still be
rightly refused with 422; nor "this asset exists" for an alert rule, nor "the operator allows
this host" for a webhook (WEBHOOK_ALLOWED_HOSTS). (Seeds bounded by 2^63 − 1 are also generated just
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

from app.main import create_app
from tests.helpers import clear_caches

KEY = "k-fuzz"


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
        return app, schemathesis.openapi.from_asgi("/openapi.json", app)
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
SEMANTIC_BODIES = {("POST", "/v1/systems"), ("POST", "/v1/systems/import"), ("POST", "/v1/assets"),
                   ("POST", "/v1/fleets/{name}/prior"), ("POST", "/v1/alert-rules"), ("POST", "/v1/webhooks")}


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
