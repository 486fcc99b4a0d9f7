"""The deployment files are right by reading: the compose file parses and wires its services in
order, the proxy balances by least connections, every variable has an example, the documents
name only services that exist, and the image starts what `make run` starts."""

from __future__ import annotations

import re

import yaml

from tests.factories import REPO

COMPOSE = REPO / "docker" / "compose.yaml"


def _compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text(encoding="utf-8"))


def test_the_compose_file_wires_database_migration_api_and_proxy_in_order():
    services = _compose()["services"]
    assert set(services) == {"db", "migrate", "api", "proxy"}
    db, migrate, api, proxy = (services[k] for k in ("db", "migrate", "api", "proxy"))
    assert db["healthcheck"]["test"] and any(v.startswith("pgdata:") for v in db["volumes"])
    assert migrate["depends_on"] == {"db": {"condition": "service_healthy"}}
    assert "alembic upgrade head" in " ".join(migrate["command"])
    assert api["depends_on"]["migrate"] == {"condition": "service_completed_successfully"}
    assert "/readyz" in " ".join(api["healthcheck"]["test"])
    assert proxy["depends_on"] == {"api": {"condition": "service_healthy"}}
    for name, service in services.items():
        image = service.get("image", "")
        assert ":" in image and not image.endswith(":latest"), f"{name} uses an unpinned image {image!r}"
    assert "pgdata" in _compose()["volumes"]


def test_the_proxy_balances_by_least_connections_over_the_replicas():
    cfg = (REPO / "docker" / "haproxy.cfg").read_text(encoding="utf-8")
    assert re.search(r"^\s*balance leastconn\s*$", cfg, re.M)
    assert "option httpchk GET /readyz" in cfg and "api:8000" in cfg


def test_every_compose_variable_has_an_example():
    used = set(re.findall(r"\$\{([A-Z_]+)", COMPOSE.read_text(encoding="utf-8")))
    example = (REPO / ".env.example").read_text(encoding="utf-8")
    given = set(re.findall(r"^([A-Z_]+)=", example, re.M))
    assert used <= given, used - given


def test_the_deployment_document_names_only_services_that_exist():
    doc = (REPO / "docs" / "deploy.md").read_text(encoding="utf-8")
    named = set(re.findall(r"service `([a-z]+)`", doc))
    assert named and named <= set(_compose()["services"]), named


def test_the_image_starts_what_make_run_starts():
    dockerfile = (REPO / "docker" / "Dockerfile").read_text(encoding="utf-8")
    makefile = (REPO / "Makefile").read_text(encoding="utf-8")
    cmd = re.search(r"^CMD (.*)$", dockerfile, re.M).group(1)
    run = makefile.split("\nrun:", 1)[1].split("\n\n", 1)[0]
    for step in ("-m app.seed examples/steam_turbine.json", "PROMETHEUS_MULTIPROC_DIR=", "-m app.serve --host",
                 "--port", "--workers"):
        assert step in cmd and step in run, step
    assert "alembic upgrade head" in cmd and "migrate" in run
    assert "'.[postgres]'" in dockerfile, "the image needs the PostgreSQL driver for the compose deployment"
