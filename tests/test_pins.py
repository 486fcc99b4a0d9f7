"""The two libraries whose internals the service builds on are pinned to the minors checked here.

``app/worker_server.py`` subclasses uvicorn's ``Server`` and drives its lifespan and connection
bookkeeping (``app/serve.py`` runs those workers); ``app/db/driver.py`` reads SQLAlchemy's
compiled statements. An upgrade that changes those could break them silently, so
``pyproject.toml`` pins both to one minor, and
this test names the minors the suite ran on. Moving a pin: widen it, run the whole suite
(tests/test_serve.py and tests/db/test_driver.py above all), then update CHECKED.

``app/api/routes/measurements.py`` also reads a request's path as Starlette's router does
(``starlette._utils.get_route_path``, a private helper of the version FastAPI brings): its
behaviour is checked below, so a Starlette that moves or changes it fails here first.

Every other private name the service reaches into is checked here too: NumPy's
``numpy._core._multiarray_umath`` CPU-feature tables (``app/estimation/platform.py``), and the
standard library's ``http.client.HTTPConnection._create_connection`` that the webhook post
replaces to connect under its deadline (``app/services/webhook_http.py``).
"""

from __future__ import annotations

import re
import tomllib
from importlib.metadata import version
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: distribution -> the minor the suite was run against
CHECKED = {"uvicorn": "0.58", "sqlalchemy": "2.1"}


def _requirement(name: str) -> str:
    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    (spec,) = [d for d in deps if re.match(rf"{name}(\[|>|<|=|$)", d, re.I)]
    return spec


@pytest.mark.parametrize("name", sorted(CHECKED))
def test_the_pin_is_the_checked_minor_and_is_installed(name: str) -> None:
    minor = CHECKED[name]
    major, sub = minor.split(".")
    spec = _requirement(name)
    assert f">={minor}" in spec and f"<{major}.{int(sub) + 1}" in spec, spec
    installed = version(name)
    assert installed == minor or installed.startswith(minor + "."), (name, installed, minor)


def test_the_uvicorn_internals_the_server_uses_exist() -> None:
    import uvicorn
    from uvicorn.config import STARTUP_FAILURE
    from uvicorn.server import ServerState

    assert isinstance(STARTUP_FAILURE, int)
    state = ServerState()
    assert isinstance(state.tasks, set) and isinstance(state.connections, set)
    server = uvicorn.Server(uvicorn.Config("app.main:app"))
    for attr in ("server_state", "should_exit", "started", "config", "startup", "shutdown", "main_loop"):
        assert hasattr(server, attr), attr


def test_the_compiled_statement_attributes_the_driver_reads_exist() -> None:
    from sqlalchemy import Column, Integer, MetaData, String, Table, bindparam, insert, select
    from sqlalchemy.dialects import postgresql, sqlite

    table = Table("t", MetaData(), Column("a", Integer), Column("b", String))
    for dialect in (sqlite.dialect(), postgresql.psycopg.dialect()):
        for statement in (insert(table), select(table).where(table.c.a == bindparam("x"))):
            compiled = statement.compile(dialect=dialect)
            assert isinstance(compiled.string, str) and isinstance(compiled.positional, bool)
            assert hasattr(compiled, "binds") and hasattr(compiled, "positiontup")
            for bind in compiled.binds.values():
                assert hasattr(bind.type.dialect_impl(dialect), "bind_processor")


def test_the_starlette_route_path_helper_the_stream_route_uses_reads_the_path_without_the_root_path() -> None:
    from starlette._utils import get_route_path

    scope = {"type": "http", "path": "/api/v1/assets/A/measurements/stream", "root_path": "/api"}
    assert get_route_path(scope) == "/v1/assets/A/measurements/stream"
    assert get_route_path({"type": "http", "path": "/v1/x", "root_path": ""}) == "/v1/x"


def test_the_numpy_cpu_feature_tables_the_platform_record_reads_exist() -> None:
    import importlib

    import numpy as np

    from app.estimation import platform

    umath = importlib.import_module("numpy._core._multiarray_umath")
    assert platform._umath is umath
    features = umath.__cpu_features__
    assert isinstance(features, dict) and features and all(isinstance(v, bool) for v in features.values())
    assert isinstance(umath.__cpu_baseline__, list) and isinstance(umath.__cpu_dispatch__, list)
    assert int(np.__version__.split(".")[0]) >= 2  # numpy 1.x kept them in numpy.core instead


def test_the_http_client_connection_hook_the_webhook_post_replaces_is_used_to_connect() -> None:
    import http.client
    import socket

    made: list[tuple[str, int]] = []
    conn = http.client.HTTPConnection("192.0.2.1", 80, timeout=1)
    assert callable(conn._create_connection)  # type: ignore[attr-defined]

    def refuse(address: tuple[str, int], *args: object) -> socket.socket:
        made.append(address)
        raise ConnectionRefusedError("refused here")

    conn._create_connection = refuse  # type: ignore[attr-defined]
    with pytest.raises(ConnectionRefusedError, match="refused here"):
        conn.connect()
    assert made == [("192.0.2.1", 80)]
