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


def test_the_document_is_valid_openapi_and_its_operation_ids_read_well():
    """openapi-spec-validator accepts the committed document; every operation has one tag and a
    unique lower-camel-case operationId (the contract generated clients name their calls by)."""
    import re

    from openapi_spec_validator import validate

    spec = json.loads(OPENAPI.read_text(encoding="utf-8"))
    validate(spec)
    ops = [(path, method, op) for path, item in spec["paths"].items() for method, op in item.items()]
    ids = [op["operationId"] for _, _, op in ops]
    assert len(ids) == len(set(ids)), ids
    for path, method, op in ops:
        assert re.fullmatch(r"[a-z][A-Za-z0-9]*", op["operationId"]), (path, method, op["operationId"])
        assert len(op.get("tags", [])) == 1, (path, method)
    by_id = {op["operationId"]: (method.upper(), path) for path, method, op in ops}
    assert by_id["createAsset"] == ("POST", "/v1/assets")
    assert by_id["readAssetRul"] == ("GET", "/v1/assets/{asset_id}/rul")
    assert by_id["retractMeasurement"] == ("DELETE", "/v1/assets/{asset_id}/measurements/{seq}")


def test_integer_schemas_have_integer_bounds():
    """An integer's bounds are JSON integers (a float 9.223372036854776e+18 is not the bound it
    stands for); found in the committed document, with a hand-made one to show the walk works."""
    from app.api.openapi_extras import integer_bounds

    def walk(node, found):
        if isinstance(node, dict):
            if node.get("type") == "integer":
                found.extend((k, v) for k, v in node.items() if k in ("minimum", "maximum"))
            for value in node.values():
                walk(value, found)
        elif isinstance(node, list):
            for value in node:
                walk(value, found)
        return found

    bounds = walk(json.loads(OPENAPI.read_text(encoding="utf-8")), [])
    assert bounds and all(type(v) is int for _, v in bounds), [b for b in bounds if type(b[1]) is not int]
    made = integer_bounds({"anyOf": [{"type": "integer", "maximum": 9007199254740991.0, "minimum": 0.0},
                                     {"type": "number", "maximum": 1.0}]})
    assert made["anyOf"][0] == {"type": "integer", "maximum": 9007199254740991, "minimum": 0}
    assert type(made["anyOf"][1]["maximum"]) is float


def test_every_422_is_a_problem_and_security_is_stated_once_with_an_open_option():
    spec = json.loads(OPENAPI.read_text(encoding="utf-8"))
    assert "HTTPValidationError" not in json.dumps(spec)
    for path, item in spec["paths"].items():
        for method, op in item.items():
            if "422" in op["responses"]:
                content = op["responses"]["422"]["content"]
                assert content["application/problem+json"]["schema"] == {"$ref": "#/components/schemas/Problem"}, \
                    f"{method} {path}"
            assert "security" not in op, f"{method} {path} states its own security"
    assert spec["security"][0] == {} and {"HTTPBearer": []} in spec["security"]
    assert set(spec["components"]["securitySchemes"]) == {"HTTPBearer", "APIKeyHeader"}


def test_every_schema_has_one_name_of_its_own():
    """Two models of one name are published as ``Name-Input`` and ``Name-Output``, which generated
    clients cannot tell apart (openapi-python-client dropped the RUL answers over it)."""
    names = json.loads(OPENAPI.read_text(encoding="utf-8"))["components"]["schemas"]
    assert not [n for n in names if n.endswith(("-Input", "-Output"))]
