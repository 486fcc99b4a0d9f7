"""The OpenAPI document's extras: stable operation ids, and the schemas that routes
reference by hand.

Operation ids are the endpoint function's name in lower camel case (``create_asset`` →
``createAsset``, ``read_asset_rul`` → ``readAssetRul``): short, readable in generated
clients, and stable as long as the function keeps its name (a rename is a contract change,
noted in CHANGELOG.md). Schemas that routes reference by hand (bodies parsed from the raw
request, such as the JSON/NDJSON measurement ingest) are added to the components, so
``$ref``s in ``openapi_extra`` resolve."""

from __future__ import annotations

import json
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute
from pydantic import BaseModel

from app.api.problem_document import PROBLEM_MEDIA_TYPE
from app.api.problems import problem_responses
from app.schemas.measurements import Estimate, MeasurementBatch, MeasurementIn

EXTRA_MODELS: tuple[type[BaseModel], ...] = (MeasurementBatch, MeasurementIn, Estimate)
REF_TEMPLATE = "#/components/schemas/{model}"
#: Bounds FastAPI's document models hold as floats; on an integer schema they are written as
#: integers again, so 2^53 − 1 reads as 9007199254740991, not 9007199254740991.0.
INTEGER_BOUNDS = ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum", "multipleOf")


def integer_bounds(node: Any) -> Any:
    """``node`` with the bounds of every ``"type": "integer"`` schema in it written as integers."""
    if isinstance(node, list):
        return [integer_bounds(item) for item in node]
    if not isinstance(node, dict):
        return node
    out = {key: integer_bounds(value) for key, value in node.items()}
    if out.get("type") == "integer":
        for key in INTEGER_BOUNDS:
            value = out.get(key)
            if isinstance(value, float) and value.is_integer():
                out[key] = int(value)
    return out


#: Who may call: without a key when the service runs open (``{}``, no requirement), else a key
#: as a bearer token or in ``X-API-Key``. Declared once for the document instead of per
#: operation, so generated clients accept a plain client as well as an authenticated one.
SECURITY: list[dict[str, list[str]]] = [{}, {"HTTPBearer": []}, {"APIKeyHeader": []}]
SECURITY_NOTE = """

**Keys.** With `PHM_API_KEYS` set, every `/v1` operation needs a key, as
`Authorization: Bearer <key>` or `X-API-Key: <key>`, and answers 401 without one; without it
the service runs open and no key is needed. The document says so once, with an empty
requirement beside the two schemes."""


def problem_422(schema: dict[str, Any]) -> None:
    """Every 422 of ``schema`` documented as a Problem; FastAPI's own validation schemas dropped.

    FastAPI declares ``HTTPValidationError`` for an operation with parameters that declares no
    422 of its own, but the service answers every validation error with a Problem. A webhook
    payload's 422 (the receiver's answer, which the service only records) is left out.
    """
    problem = problem_responses(422)[422]
    entry = {"description": problem["description"],
             "content": {media: {"schema": {"$ref": "#/components/schemas/Problem"}}
                         for media in (PROBLEM_MEDIA_TYPE, "application/json")}}
    for item in schema.get("paths", {}).values():
        for operation in item.values():
            responses = operation.get("responses", {})
            if "HTTPValidationError" in str(responses.get("422", "")):
                responses["422"] = entry
    for item in schema.get("webhooks", {}).values():  # what a receiver answers is its own business
        for operation in item.values():
            if "HTTPValidationError" in str(operation.get("responses", {}).get("422", "")):
                del operation["responses"]["422"]
    schemas = schema.get("components", {}).get("schemas", {})
    for name in ("HTTPValidationError", "ValidationError"):
        schemas.pop(name, None)


#: The component a request describes: the schemas under it declare no ``default``s (below).
COMPONENT_ROOT = "ComponentCreate"
UNSET_NOTE = """

A field left out is resolved by the service when the component is created: copied from the
fleet for a prior `from_fleet` (its noise levels and disturbance settings), otherwise the
value its description names. The answer (`GET /v1/assets/{id}`) shows every resolved value.
Send only the fields you mean: a value sent is taken as explicit, and wins over the fleet's."""


def _referenced(node: Any, out: set[str]) -> set[str]:
    if isinstance(node, dict):
        for key, value in node.items():
            if key == "$ref" and isinstance(value, str):
                out.add(value.rsplit("/", 1)[-1])
            else:
                _referenced(value, out)
    elif isinstance(node, list):
        for value in node:
            _referenced(value, out)
    return out


def defaults_as_text(schema: dict[str, Any]) -> None:
    """No ``default`` in the schemas of a component's body: each one is said in words instead.

    A client generated from the document sends every field that declares a default, and the
    service takes a field sent as explicit, so a generated body would override what a fleet
    supplies (``process_noise``, ``liu_west``…) with the engine's own value. Without the
    keyword the generated field is unset and not sent, as a hand-written dict would leave it.
    """
    schemas = schema.get("components", {}).get("schemas", {})
    if COMPONENT_ROOT not in schemas:
        return
    seen: set[str] = set()
    todo = [COMPONENT_ROOT]
    while todo:
        name = todo.pop()
        if name in seen or name not in schemas:
            continue
        seen.add(name)
        todo.extend(_referenced(schemas[name], set()) - seen)
    for name in seen:
        for prop in schemas[name].get("properties", {}).values():
            if "default" not in prop:
                continue
            default = prop.pop("default")
            if default is not None:
                shown = json.dumps(default)
                prop["description"] = (prop.get("description", "").rstrip() + f" Unset: {shown}.").lstrip()
    root = schemas[COMPONENT_ROOT]
    root["description"] = root.get("description", "").rstrip() + UNSET_NOTE


def json_bodies_415(schema: dict[str, Any]) -> None:
    """An operation whose body is JSON only also answers 415 for a body in another media type."""
    problem = problem_responses(415)[415]
    entry = {"description": problem["description"],
             "content": {PROBLEM_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/Problem"}}}}
    for item in schema.get("paths", {}).values():
        for operation in item.values():
            content = operation.get("requestBody", {}).get("content", {})
            if list(content) == ["application/json"]:
                operation["responses"].setdefault("415", entry)


def document_security(schema: dict[str, Any]) -> None:
    """The requirement stated once for the document (:data:`SECURITY`), none per operation."""
    for item in schema.get("paths", {}).values():
        for operation in item.values():
            operation.pop("security", None)
    schema["security"] = SECURITY
    schema["info"]["description"] = schema["info"].get("description", "") + SECURITY_NOTE


def operation_id(route: APIRoute) -> str:
    """The route's operationId: its endpoint's name in lower camel case."""
    head, *rest = route.name.split("_")
    return head + "".join(part[:1].upper() + part[1:] for part in rest)


def install_openapi_extras(app: FastAPI) -> None:
    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = get_openapi(title=app.title, version=app.version, description=app.description,
                                 routes=app.routes, webhooks=app.webhooks.routes)
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            for model in EXTRA_MODELS:
                body = model.model_json_schema(ref_template=REF_TEMPLATE)
                for name, definition in body.pop("$defs", {}).items():
                    components.setdefault(name, definition)
                components.setdefault(model.__name__, body)
            problem_422(schema)
            defaults_as_text(schema)
            json_bodies_415(schema)
            document_security(schema)
            app.openapi_schema = integer_bounds(schema)
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
