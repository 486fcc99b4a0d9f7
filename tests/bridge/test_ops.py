"""The bridge's operations side: its HTTP endpoints and its JSON log lines."""

from __future__ import annotations

import json
import logging
import subprocess
import sys

import httpx

from app.bridge.ops import BridgeMetrics, OpsServer
from app.log_lines import JsonFormatter
from tests.processes import REPO


def test_metrics_health_and_readiness_are_served():
    metrics = BridgeMetrics()
    metrics.received.labels("crack").inc(3)
    state = {"ready": False}
    server = OpsServer("127.0.0.1", 0, metrics, lambda: (True, state["ready"], {"broker": "disconnected"}))
    server.start()
    try:
        base = f"http://127.0.0.1:{server.port}"
        text = httpx.get(f"{base}/metrics").text
        assert 'resonance_bridge_received_total{source="crack"} 3.0' in text
        assert httpx.get(f"{base}/healthz").status_code == 200
        not_ready = httpx.get(f"{base}/readyz")
        assert not_ready.status_code == 503 and not_ready.json() == {"broker": "disconnected"}
        state["ready"] = True
        assert httpx.get(f"{base}/readyz").status_code == 200
        assert httpx.get(f"{base}/other").status_code == 404
    finally:
        server.stop()


def test_a_log_line_carries_its_fields():
    record = logging.LogRecord("app.bridge", logging.WARNING, __file__, 1, "refused %s", ("r-1",), None)
    record.fields = {"topic": "plant/x", "status": 422, "msg": "not this one"}
    line = json.loads(JsonFormatter().format(record))
    assert line["msg"] == "refused r-1" and line["topic"] == "plant/x" and line["status"] == 422
    assert line["logger"] == "app.bridge" and line["level"] == "WARNING"


def test_the_bridge_imports_nothing_of_the_service():
    code = ("import sys, app.bridge.run, app.cli.bridge; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'fastapi', 'sqlalchemy', 'starlette', 'numpy', "
            "'scipy', 'alembic'}), sorted(m for m in sys.modules if m.startswith(('app.api', 'app.db', "
            "'app.services', 'app.estimation', 'app.schemas'))))")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[] []"
