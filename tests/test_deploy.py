"""The deployment files are right by reading: the compose file parses and wires its services in
order, the proxy balances by least connections, every variable has an example, the documents
name only services that exist, and the image starts what `make run` starts."""

from __future__ import annotations

import re

import pytest
import yaml

from tests.factories import REPO

COMPOSE = REPO / "docker" / "compose.yaml"


def _compose() -> dict:
    return yaml.safe_load(COMPOSE.read_text(encoding="utf-8"))


def test_the_compose_file_wires_database_migration_api_and_proxy_in_order():
    services = _compose()["services"]
    assert set(services) == {"db", "migrate", "api", "proxy", "mosquitto", "bridge"}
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
    extras = set(re.search(r"pip install [^\n]*-e '\.\[([a-z,]+)\]'", dockerfile).group(1).split(","))
    assert "postgres" in extras, "the image needs the PostgreSQL driver for the compose deployment"
    assert "bridge" in extras, "the image runs the bridge service too"


def _env_example() -> dict[str, str]:
    text = (REPO / ".env.example").read_text(encoding="utf-8")
    return dict(re.findall(r"^([A-Z_]+)=(.*)$", text, re.M))


def _interpolate(value: str, env: dict[str, str]) -> str:
    """Compose's ``${VAR}``, ``${VAR:-default}`` and ``${VAR:?message}`` over ``env``."""
    def one(found: re.Match) -> str:
        name, op, arg = found.group(1), found.group(2), found.group(3) or ""
        given = env.get(name, "")
        if op == ":?" and not given:
            raise KeyError(f"{name} is required: {arg}")
        return given or (arg if op == ":-" else "")
    return re.sub(r"\$\{([A-Z_]+)(?:(:-|:\?)([^}]*))?\}", one, value)


def test_the_documented_compose_start_finds_its_env_file_and_every_required_variable():
    """`cp .env.example X` then `docker compose -f F up`: X must be F's folder's .env (Compose's
    project directory), and with the example's values every `${VAR:?}` resolves."""
    doc = (REPO / "docs" / "deploy.md").read_text(encoding="utf-8")
    copied = re.search(r"^cp \.env\.example (\S+)", doc, re.M).group(1)
    compose_file = re.search(r"^docker compose -f (\S+) up -d$", doc, re.M).group(1)
    assert (REPO / copied).resolve() == (REPO / compose_file).parent.resolve() / ".env", (copied, compose_file)
    assert (REPO / compose_file).resolve() == COMPOSE.resolve()
    env = _env_example()
    for service in _compose()["services"].values():
        for value in (service.get("environment") or {}).values():
            _interpolate(str(value), env)  # raises on a required variable the example leaves empty
    with pytest.raises(KeyError, match="POSTGRES_PASSWORD"):  # the check itself: an empty .env stops the start
        _interpolate(str(_compose()["services"]["db"]["environment"]["POSTGRES_PASSWORD"]), {})


def test_the_example_system_is_seeded_for_the_tenant_the_api_serves():
    """The one-shot seed sees the API's keys (and SEED_TENANT), so it picks the first key's tenant."""
    services = _compose()["services"]
    migrate, api = services["migrate"]["environment"], services["api"]["environment"]
    assert "app.seed" in " ".join(services["migrate"]["command"])
    env = _env_example()
    assert _interpolate(migrate["PHM_API_KEYS"], env) == _interpolate(api["PHM_API_KEYS"], env)
    assert "SEED_TENANT" in migrate


def test_the_seed_picks_seed_tenant_then_the_first_key_tenant(monkeypatch):
    from app.config import get_settings
    from app.seed import seed_tenant

    monkeypatch.delenv("PHM_API_KEYS_FILE", raising=False)
    monkeypatch.setenv("PHM_API_KEYS", "plant-a:ka,plant-b:kb")
    monkeypatch.setenv("SEED_TENANT", "")
    get_settings.cache_clear()
    try:
        assert seed_tenant() == "plant-a"
        monkeypatch.setenv("SEED_TENANT", "plant-b")
        assert seed_tenant() == "plant-b"
    finally:
        get_settings.cache_clear()


def test_the_proxy_does_not_publish_metrics():
    cfg = (REPO / "docker" / "haproxy.cfg").read_text(encoding="utf-8")
    public = cfg.split("frontend public", 1)[1].split("\nbackend", 1)[0]
    assert re.search(r"^\s*http-request deny .*if \{ path,url_dec -m beg /metrics \}\s*$", public, re.M)


def test_the_image_health_check_follows_its_port():
    dockerfile = (REPO / "docker" / "Dockerfile").read_text(encoding="utf-8")
    check = re.search(r"^HEALTHCHECK (.*)$", dockerfile, re.M).group(1)
    assert "${PORT}" in check and ":8000" not in check and not check.startswith("CMD [")


def test_the_bridge_and_its_broker_run_with_their_profile_and_the_example_mapping():
    from app.bridge.mapping import load_mapping

    services = _compose()["services"]
    bridge, broker = services["bridge"], services["mosquitto"]
    assert bridge["profiles"] == broker["profiles"] == ["bridge"]
    for name, service in services.items():
        if name not in ("bridge", "mosquitto"):
            assert "profiles" not in service, f"{name} must start without a profile"
    assert bridge["depends_on"]["mosquitto"] == {"condition": "service_healthy"}
    mounts = dict(v.rsplit(":", 2)[:2] if v.endswith(":ro") else v.split(":", 1) for v in bridge["volumes"])
    mapping_mount = bridge["command"][-1]
    assert bridge["command"][:2] == ["resonance", "bridge"]
    source = next(src for src, dst in mounts.items() if dst == mapping_mount)
    mapping = (COMPOSE.parent / source).resolve()
    assert mapping == REPO / "examples" / "bridge" / "steam_turbine.toml"
    conf = next(v for v in broker["volumes"] if v.endswith(":/mosquitto/config/mosquitto.conf:ro"))
    text = (COMPOSE.parent / conf.split(":", 1)[0]).read_text(encoding="utf-8")
    assert re.search(r"^persistence true$", text, re.M), "the bridge's session must survive a broker restart"
    assert broker["ports"] == ["127.0.0.1:${MQTT_PORT:-1883}:1883"], "the broker is published on loopback only"
    env = {k: _interpolate(str(v), {**_env_example(), "BRIDGE_ASSET": "a-1"}) for k, v in bridge["environment"].items()}
    m = load_mapping(mapping, env)
    assert (m.broker.host, m.broker.port) == ("mosquitto", 1883) and m.service_url == "http://proxy:8000"
    assert m.service_key == _env_example()["BRIDGE_API_KEY"] and m.listen == ("0.0.0.0", 9108)
    assert m.queue.path.startswith("/srv/var/") and "/srv/var" in mounts.values()
    assert "9108/healthz" in " ".join(bridge["healthcheck"]["test"])
