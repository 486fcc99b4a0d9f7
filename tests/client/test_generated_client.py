"""A client generated from ``openapi/openapi.json`` with openapi-python-client parses every answer.

The generator must find every schema it can read (no "Unable to parse"; the only pieces it
leaves out are the bodies it has no type for: the XML of the ``.xfmv`` routes and the NDJSON
stream), and the generated functions, against a live service, read a state, an RUL, a fleet
fit, the event feed and the open alerts into their models (``parsed`` is never ``None``).
"""

from __future__ import annotations

import importlib
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

import httpx
import pytest

from tests.factories import REPO, asset_body, plate_measurements
from tests.helpers import build_fleet
from tests.processes import LiveServer

OPENAPI = REPO / "openapi" / "openapi.json"
#: what the generator may say it leaves out: media types it cannot type, on these operations only
UNTYPED = {"Unsupported content type application/xml", "Unsupported content type text/xml",
           "Unsupported content type application/x-ndjson"}
UNTYPED_OPERATIONS = {"POST /v1/systems/import", "GET /v1/systems/{system_id}/export",
                      "POST /v1/assets/{asset_id}/measurements"}


@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, ModuleType]]:
    tool = Path(sys.executable).with_name("openapi-python-client")
    tool_path = str(tool) if tool.exists() else shutil.which("openapi-python-client")
    assert tool_path, "openapi-python-client is not installed (it is in the dev extra)"
    root = tmp_path_factory.mktemp("generated")
    run = subprocess.run([tool_path, "generate", "--path", str(OPENAPI), "--output-path", str(root / "gen_api"),
                          "--meta", "none"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    sys.path.insert(0, str(root))
    try:
        importlib.import_module("gen_api.models")
        importlib.import_module("gen_api.client")
        yield run.stdout + run.stderr, importlib.import_module("gen_api")
    finally:
        sys.path.remove(str(root))
        for name in [n for n in sys.modules if n == "gen_api" or n.startswith("gen_api.")]:
            del sys.modules[name]


def test_the_generator_parses_every_schema(generated: tuple[str, ModuleType]) -> None:
    output, _ = generated
    assert "Unable to parse" not in output, output
    warned = {line.split(" within ")[0].removeprefix("WARNING parsing ").strip()
              for line in output.splitlines() if line.startswith("WARNING parsing")}
    assert warned <= UNTYPED_OPERATIONS, warned - UNTYPED_OPERATIONS
    reasons = {line.strip() for line in output.splitlines() if line.startswith("Unsupported content type")}
    assert reasons <= UNTYPED, reasons - UNTYPED
    dropped = [line for line in output.splitlines() if line.startswith("Cannot parse response")]
    assert all("application/xml" in line for line in dropped), dropped


def test_one_module_per_operation_and_a_plain_client_will_do(generated: tuple[str, ModuleType]) -> None:
    """Functions are named by operationId; security is optional in the document (an open service
    needs no key), so every function takes a plain ``Client`` as well as an authenticated one."""
    for module in ("assets.create_asset", "assets.read_asset_rul", "measurements.retract_measurement",
                   "fleets.fit_fleet_prior", "alerts.acknowledge_alert"):
        function = importlib.import_module(f"gen_api.api.{module}").sync
        accepted = getattr(function.__annotations__["client"], "__args__", ())
        assert {t.__name__ for t in accepted} == {"AuthenticatedClient", "Client"}, module


def _call(module: str, gen: ModuleType, client: Any, model: str, **kwargs: Any) -> Any:
    response = importlib.import_module(f"gen_api.api.{module}").sync_detailed(client=client, **kwargs)
    assert response.status_code // 100 == 2, (module, response.status_code, response.content[:500])
    assert response.parsed is not None, f"{module}: the answer was not parsed"
    assert type(response.parsed).__name__ == model, (module, type(response.parsed))
    return response.parsed


def test_the_generated_client_reads_state_rul_fleet_fit_events_and_alerts(
        generated: tuple[str, ModuleType], live: LiveServer) -> None:
    _, gen = generated
    client = gen.client.Client(base_url=live.url)  # an open service: no AuthenticatedClient needed
    with httpx.Client(base_url=live.url, timeout=60) as http:
        body = asset_body("generated-client", n_particles=300)
        created = _call("assets.create_asset", gen, client, "AssetPublic",
                        body=gen.models.AssetCreate.from_dict(body))
        asset = created.id
        rule = {"asset_id": asset, "condition": {"crack_mean_m": {"at_least": 0.0101}}}
        assert http.post("/v1/alert-rules", json=rule).status_code == 201
        r = http.post(f"/v1/assets/{asset}/measurements", json={"measurements": plate_measurements(4)})
        assert r.status_code == 200, r.text
        build_fleet(http, "generated-fleet")
    _call("assets.read_asset_state", gen, client, "AssetState", asset_id=asset)
    rul = _call("assets.read_asset_rul", gen, client, "AssetRul", asset_id=asset)
    assert rul.components[0].rul_cycles.quantiles is not None and rul.system.reliability
    fit = _call("fleets.fit_fleet_prior", gen, client, "FleetFitPublic", name="generated-fleet",
                body=gen.models.FleetSettings.from_dict({}))
    assert fit.status == "succeeded"
    events = _call("alerts.list_alert_events", gen, client, "AlertEventsPublic", asset=asset)
    assert [e.type_.value for e in events.items] == ["raised"] and events.next_ == str(events.items[0].position)
    alerts = _call("alerts.list_open_alerts", gen, client, "OpenAlertsPublic", asset=asset)
    assert alerts.total == 1 and alerts.items[0].since.id == events.items[0].id


def _built(gen: ModuleType, body: dict[str, Any]) -> Any:
    """``body`` as a generated client's user builds it: the model and estimator by their
    constructors (which fill in whatever defaults the document declares), the rest from dicts."""
    m = gen.models
    (component,) = body["components"]
    model = dict(component["model"])
    built = m.ModelIn(geometry=m.GeometryConfig.from_dict(model.pop("geometry")),
                      load=m.LoadConfig.from_dict(model.pop("load")), critical_crack_m=model.pop("critical_crack_m"),
                      prior=m.PriorIn.from_dict(model.pop("prior")))
    assert not {k for k in model if k not in ("stress_ratio",)}, model  # the test's body sets nothing else
    estimator = m.EstimatorConfig(n_particles=component["estimator"]["n_particles"])
    return m.AssetCreate(name=body["name"], seed=body["seed"],
                         components=[m.ComponentCreate(id=component["id"], model=built, estimator=estimator)])


def test_a_from_fleet_body_means_the_same_as_a_dict_typed_and_generated(
        generated: tuple[str, ModuleType], live: LiveServer) -> None:
    """One ``from_fleet`` body sent three ways (a dict, a model of ``app.client.models`` through
    ``app.client``, a generated client's model) stores the same component, whose noise levels and
    kernel are the fleet's: no way of sending it fills in the engine's defaults."""
    from app.client import ResonanceClient
    from app.client import models as client_models
    from tests.helpers import from_fleet_component

    _, gen = generated
    with httpx.Client(base_url=live.url, timeout=120) as http:
        build_fleet(http, "same-body")
        assert http.post("/v1/fleets/same-body/prior").status_code == 201
        prior = http.get("/v1/fleets/same-body/prior").json()

        def body(name: str) -> dict[str, Any]:
            component = from_fleet_component("c1", "same-body")
            del component["estimator"]["method"]  # the default method, so the fleet's kernel applies
            return {"name": name, "seed": 5, "components": [component]}

        as_dict = http.post("/v1/assets", json=body("dict")).json()["id"]
        with ResonanceClient(live.url) as ours:
            typed = ours.create_asset(client_models.AssetCreate.model_validate(body("typed"))).id
        made = _call("assets.create_asset", gen, gen.client.Client(base_url=live.url), "AssetPublic",
                     body=_built(gen, body("generated")))
        stored = {name: http.get(f"/v1/assets/{aid}").json()["components"][0]
                  for name, aid in (("dict", as_dict), ("typed", typed), ("generated", made.id))}
    kept = ("model", "estimator", "method", "n_particles", "disturbance_scale", "prior_source")
    views = {name: {k: c[k] for k in kept} for name, c in stored.items()}
    assert views["typed"] == views["dict"] and views["generated"] == views["dict"]
    model = views["dict"]["model"]
    assert model["process_noise"] == prior["noise"]["process_noise"], (model, prior["noise"])
    assert model["measurement_noise_m"] == prior["noise"]["measurement_noise_m"]
