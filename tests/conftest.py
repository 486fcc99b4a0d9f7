"""Shared fixtures: a migrated temporary SQLite database and an ASGI client.

The schema is always created by running the Alembic migrations (never
``create_all``). Migrations run once into a template file that each test
copies, so every test starts from an empty, migrated database.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from app.db.migrations import upgrade_to_head
from tests.helpers import clear_caches, shared_app
from tests.processes import LiveServer, ServiceProcess

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"



@pytest.fixture(scope="session")
def migrated_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("template") / "template.db"
    upgrade_to_head(f"sqlite:///{path}")
    return path


@pytest.fixture
def database_url(tmp_path: Path, migrated_template: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    path = tmp_path / "resonance.db"
    shutil.copy(migrated_template, path)
    url = f"sqlite:///{path}"
    monkeypatch.setenv("DATABASE_URL", url)
    monkeypatch.delenv("PHM_API_KEYS", raising=False)
    clear_caches()
    yield url
    clear_caches()


@pytest.fixture
def client(database_url: str) -> Iterator[TestClient]:
    with TestClient(shared_app()) as test_client:
        yield test_client


@pytest.fixture
def keyed_client(database_url: str, monkeypatch: pytest.MonkeyPatch) -> Iterator[TestClient]:
    """A client against a service with two tenants, ``acme`` (key k-acme) and ``zeta`` (k-zeta)."""
    monkeypatch.setenv("PHM_API_KEYS", "acme:k-acme,zeta:k-zeta")
    clear_caches()
    with TestClient(shared_app()) as test_client:
        yield test_client


@pytest.fixture
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip(f"shared data folder {SHARED} is absent")
    return SHARED


@pytest.fixture
def service_process(tmp_path: Path) -> Iterator[Callable[..., ServiceProcess]]:
    """Starts the service as a real process: ``service_process(launcher=LiveServer, **options)`` builds the
    launcher (tests/processes.py) in a folder of its own under the test's and starts it if the launcher
    has not; every process it started is stopped after the test."""
    started: list[ServiceProcess] = []

    def start(launcher: type[ServiceProcess] = LiveServer, /, **options: object) -> ServiceProcess:
        process = launcher(tmp_path / f"service-{len(started)}", **options)  # type: ignore[arg-type]
        started.append(process)
        return process if process.proc is not None else process.start()

    try:
        yield start
    finally:
        for process in reversed(started):
            process.stop()


#: Fixtures that start a real server process, a browser or a database cluster: the tests that use them
#: are marked ``slow`` (``make test-fast`` leaves them out; ``make test`` runs everything). A test that
#: starts one itself, or takes over 3 s of CPU on its own, carries the marker beside it (docs/testing.md).
SLOW_FIXTURES = frozenset({"live", "live_server", "keyed_server", "browser", "server", "workers", "pg_client",
                           "mqtt_url", "own_broker", "service", "up", "service_process", "served"})
#: Whole modules that start processes of their own.
SLOW_MODULES = frozenset({"test_durability", "test_workers", "test_log_workers", "test_crash_torture",
                          "test_serve", "test_deploy", "test_outages", "test_postgres", "test_write_turn",
                          "test_cli_live", "test_operator_live", "test_browser"})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark the tests of real processes ``slow`` (registered in pyproject.toml)."""
    for item in items:
        module = item.module.__name__.rsplit(".", 1)[-1] if item.module is not None else ""
        if module in SLOW_MODULES or SLOW_FIXTURES.intersection(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)
