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


def test_the_bad_reading_routes_and_fields_are_in_the_document():
    """Issue: retract and correct by seq, the audit feed, include_retracted, force and the policies."""
    spec = json.loads(OPENAPI.read_text(encoding="utf-8"))
    paths = spec["paths"]
    one = paths["/v1/assets/{asset_id}/measurements/{seq}"]
    assert {"delete", "patch"} <= set(one)
    assert {"200", "404", "409", "422"} <= set(one["delete"]["responses"]) <= set(one["patch"]["responses"])
    assert "get" in paths["/v1/assets/{asset_id}/measurement-changes"]
    listed = [p["name"] for p in paths["/v1/assets/{asset_id}/measurements"]["get"]["parameters"]]
    assert "include_retracted" in listed
    schemas = spec["components"]["schemas"]
    assert "force" in schemas["MeasurementIn"]["properties"]
    assert {"treatment", "retracted_at"} <= set(schemas["MeasurementPublic"]["properties"])
    assert {"outliers", "outlier_sigma"} <= set(schemas["EstimatorConfig"]["properties"])
    assert schemas["EstimatorConfig"]["properties"]["outliers"]["enum"] == ["reject", "robust", "accept"]
    assert "max_plausible_m" in schemas["ModelIn"]["properties"]
    assert schemas["MeasurementCorrection"]["anyOf"] == [{"required": ["value"]}, {"required": ["sigma_m"]}]
