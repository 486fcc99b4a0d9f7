"""The committed ``openapi/openapi.json`` must match the application."""

from __future__ import annotations

import json
from pathlib import Path

from app.main import app

OPENAPI = Path(__file__).resolve().parents[1] / "openapi" / "openapi.json"


def test_committed_openapi_matches_the_app():
    committed = json.loads(OPENAPI.read_text(encoding="utf-8"))
    assert committed == app.openapi(), "openapi/openapi.json is stale: run `make openapi`"


def test_every_operation_is_documented():
    spec = app.openapi()
    for path, item in spec["paths"].items():
        for method, op in item.items():
            assert op.get("summary"), f"{method.upper()} {path} has no summary"
            codes = set(op["responses"])
            assert any(c.startswith("2") for c in codes), f"{method.upper()} {path}: no success response"
            if path.startswith("/v1/"):
                assert "401" in codes, f"{method.upper()} {path} does not declare 401"
            if "{" in path:
                assert "404" in codes, f"{method.upper()} {path} does not declare 404"


def test_the_fleet_routes_and_the_joint_prior_are_in_the_document():
    """SPEC §6: the fleet routes with their answers, and the joint prior and from_fleet in the asset body."""
    spec = json.loads(OPENAPI.read_text(encoding="utf-8"))
    paths = spec["paths"]
    assert {"post"} <= set(paths["/v1/fleets/{name}/prior"]) and "get" in paths["/v1/fleets/{name}/prior"]
    assert "get" in paths["/v1/fleets"] and "get" in paths["/v1/fleets/{name}/prior/fits/{fit_id}"]
    post = paths["/v1/fleets/{name}/prior"]["post"]
    assert {"201", "202", "404", "422"} <= set(post["responses"])
    schemas = spec["components"]["schemas"]
    assert {"mean", "cov"} <= set(schemas["JointNormalPrior"]["properties"])
    assert "from_fleet" in schemas["PriorIn"]["properties"] and "paris" in schemas["PriorIn"]["properties"]
    assert "disturbance_memory_cycles" in schemas["EstimatorConfig"]["properties"]
