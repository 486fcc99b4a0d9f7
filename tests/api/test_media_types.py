"""A JSON-body route told a body is in another media type answers 415, not a list of fields.

``curl -d @file`` without ``-H content-type`` sends ``application/x-www-form-urlencoded``; the
caller should hear that the media type is wrong, as the measurement ingest already says.
"""

from __future__ import annotations

import json

import pytest

from tests.factories import REPO, asset_body, steam_turbine
from tests.helpers import assert_problem

FORM = {"content-type": "application/x-www-form-urlencoded"}


@pytest.mark.parametrize("path,body,listing", [
    ("/v1/systems", steam_turbine, "/v1/systems"),
    ("/v1/assets", asset_body, "/v1/assets"),
])
def test_a_form_encoded_json_body_is_415_and_stores_nothing(client, path, body, listing):
    r = client.post(path, content=json.dumps(body()), headers=FORM)
    problem = assert_problem(r, 415)
    assert "application/json" in problem["detail"] and "x-www-form-urlencoded" in problem["detail"]
    assert client.get(listing).json()["total"] == 0


def test_a_body_without_a_content_type_is_415(client):
    """Not read as JSON: a web page may send such a body with no CORS preflight (docs/security.md)."""
    problem = assert_problem(client.post("/v1/systems", content=json.dumps(steam_turbine())), 415)
    assert "no Content-Type" in problem["detail"]
    assert client.get("/v1/systems").json()["total"] == 0


def test_json_media_types_are_read_as_json(client):
    """application/json, with a charset or not, and a +json type are JSON."""
    for headers in ({"content-type": "application/json"}, {"content-type": "application/json; charset=utf-8"},
                    {"content-type": "application/vnd.resonance+json"}):
        r = client.post("/v1/systems", content=json.dumps(steam_turbine()), headers=headers)
        assert r.status_code == 201, (headers, r.text)


def test_an_invalid_json_body_is_still_a_422_naming_the_field(client):
    body = steam_turbine()
    body["name"] = ""
    assert_problem(client.post("/v1/systems", json=body), 422, ["body", "name"])


def test_the_document_declares_415_on_every_json_only_body():
    spec = json.loads((REPO / "openapi" / "openapi.json").read_text(encoding="utf-8"))
    checked = 0
    for path, item in spec["paths"].items():
        for method, op in item.items():
            if list(op.get("requestBody", {}).get("content", {})) == ["application/json"]:
                assert "415" in op["responses"], f"{method} {path}"
                checked += 1
    assert checked >= 5


@pytest.mark.parametrize("path,listing", [("/v1/systems", "/v1/systems"), ("/v1/assets", "/v1/assets"),
                                          ("/v1/alert-rules", "/v1/alert-rules")])
def test_a_json_body_that_is_not_utf8_is_a_422_at_the_body(client, path, listing):
    """JSON is UTF-8 text: other bytes are a body that cannot be decoded, a 422 at ["body"] with
    its errors (it was a bare 400), and nothing is stored."""
    r = client.post(path, content=b'{"name": "\xff\xfe"}', headers={"content-type": "application/json"})
    problem = assert_problem(r, 422, ["body"])
    assert "UTF-8" in problem["errors"][0]["msg"]
    assert client.get(listing).json()["total"] == 0
