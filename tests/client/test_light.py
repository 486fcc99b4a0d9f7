"""The client and the command line import nothing of the service, and importing the client is cheap.

Each check runs in a fresh interpreter and lists ``sys.modules``: the server's packages
(schemas, estimation, API, services, database, FRAM) and numpy, scipy, networkx, FastAPI and
SQLAlchemy must not be there, after an import and after real use (answers read into models,
an error answer, a stream line, CLI commands on a mocked service). The import time itself is
a benchmark (``python -m bench.client_import``), not a test.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

from tests.processes import REPO

SERVER = ("app.schemas", "app.estimation", "app.api", "app.services", "app.db", "app.fram", "app.main",
          "app.config", "app.seed", "app.serve", "app.observability")
HEAVY = ("numpy", "scipy", "networkx", "fastapi", "sqlalchemy", "starlette", "uvicorn", "alembic")


def _modules(script: str) -> list[str]:
    code = textwrap.dedent(script) + "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))\n"
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def _server_modules(modules: list[str]) -> list[str]:
    return [name for name in modules
            if name.startswith(tuple(p + "." for p in SERVER)) or name in SERVER
            or name.split(".")[0] in HEAVY]


def test_importing_the_client_loads_neither_the_service_nor_the_models() -> None:
    modules = _modules("import app.client")
    assert _server_modules(modules) == []
    # the models (and pydantic) are imported with the first answer read: that is what keeps the import cheap
    assert "app.client.models" not in modules and "pydantic" not in modules


def test_importing_the_command_line_loads_nothing_of_the_service() -> None:
    assert _server_modules(_modules("import app.cli")) == []


def test_using_the_client_and_the_command_line_loads_nothing_of_the_service() -> None:
    modules = _modules('''
        import io
        import httpx
        import app.client
        from app.cli import main
        from app.client import ResonanceClient, ResonanceError

        def handler(request):
            if request.url.path == "/healthz":
                return httpx.Response(200, json={"status": "ok"})
            if request.url.path == "/v1/assets":
                return httpx.Response(200, json={"items": [], "total": 0})
            return httpx.Response(422, json={"title": "Unprocessable Content", "status": 422, "detail": "bad",
                                             "errors": [{"loc": ["query", "limit"], "msg": "too big"}]},
                                  headers={"Content-Type": "application/problem+json"})

        with ResonanceClient("http://svc", transport=httpx.MockTransport(handler)) as client:
            assert client.healthz().status == "ok"
            try:
                client.list_systems(limit=10**6)
            except ResonanceError as exc:
                assert exc.status == 422
        app.client._core.stream_item('{"type": "about:blank", "title": "Conflict", "status": 409, "detail": "x"}')
        for argv in (["assets", "list"], ["systems", "list", "--json"], ["measurements", "push", "--help"]):
            try:
                main(argv, transport=httpx.MockTransport(handler), stdout=io.StringIO(), stderr=io.StringIO())
            except SystemExit:
                pass
    ''')
    assert "app.client.models" in modules  # the answers were read into the models
    assert _server_modules(modules) == []
