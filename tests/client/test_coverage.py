"""The client covers every operation of openapi/openapi.json, sync and async, as the document describes it.

For each ``operationId`` there is a description in ``app.client._endpoints`` (named after it in
snake case) whose method and path are the document's, which reads the answer into the model
the document declares, and a method of that name on ``ResonanceClient`` and on
``AsyncResonanceClient`` (awaitable, same parameters) that sends exactly that request.
"""

from __future__ import annotations

import asyncio
import inspect
import json
import re
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.client import NO_RETRIES, AsyncResonanceClient, ResonanceClient, ResonanceError, models
from app.client import _core as core
from app.client import _endpoints as endpoints

OPENAPI = Path(__file__).resolve().parents[2] / "openapi" / "openapi.json"
DOCUMENT = json.loads(OPENAPI.read_text(encoding="utf-8"))
OPERATIONS = {op["operationId"]: (method.upper(), path, op)
              for path, item in DOCUMENT["paths"].items() for method, op in item.items()}

#: a value for each required parameter of the operations, by name
PLACEHOLDERS: dict[str, Any] = {
    "system_id": "sys-1", "asset_id": "asset-1", "name": "rotors", "fit_id": "fit-1", "rule_id": "rule-1",
    "webhook_id": "hook-1", "event_id": "ev-1", "seq": 7, "budget": 100, "definition": {"name": "s", "units": []},
    "body": {},
    "xfmv": b"<FM/>", "measurements": [{"component": "c1", "cycles": 1.0, "value": 0.01}],
    "record_id": 3, "loads": [{"component": "c1", "cycles": 1.0, "load": {"delta_sigma_mpa": 80.0}}],
    "future_duty": [{"load": {"delta_sigma_mpa": 80.0}}],
    "component": "c1", "unit_id": "f7", "labels": ["test-record"],
    "cycles": 1050.0, "kind": "repair", "crack_m": (0.001, 0.0001),
}
#: optional arguments an operation needs to be valid at all
EXTRA: dict[str, dict[str, Any]] = {"correct_measurement": {"value": 0.011}, "patch_load": {"cycles": 2.0}}


def snake(operation_id: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", operation_id).lower()


def arguments(function: Any) -> dict[str, Any]:
    params = inspect.signature(function).parameters.values()
    required = {p.name: PLACEHOLDERS[p.name] for p in params
                if p.name != "self" and p.default is inspect.Parameter.empty}
    return {**required, **EXTRA.get(function.__name__, {})}


def path_pattern(template: str) -> re.Pattern[str]:
    return re.compile("^" + re.sub(r"\\\{[^}]+\\\}", "[^/]+", re.escape(template)) + "$")


def declared_model(op: dict[str, Any]) -> tuple[str | None, bool]:
    """The model name of the operation's JSON success answer, and whether it is an array of them."""
    for status, answer in op["responses"].items():
        if not status.startswith("2"):
            continue
        schema = answer.get("content", {}).get("application/json", {}).get("schema") or {}
        if "$ref" in schema:
            return schema["$ref"].rsplit("/", 1)[1], False
        if schema.get("type") == "array" and "$ref" in schema.get("items", {}):
            return schema["items"]["$ref"].rsplit("/", 1)[1], True
    return None, False


def test_the_document_has_operations() -> None:
    assert len(OPERATIONS) > 40 and "readAssetRul" in OPERATIONS


@pytest.mark.parametrize("operation_id", sorted(OPERATIONS))
def test_each_operation_is_described_as_the_document_says(operation_id: str) -> None:
    method, template, op = OPERATIONS[operation_id]
    describe = getattr(endpoints, snake(operation_id), None)
    assert describe is not None, f"app.client._endpoints has no {snake(operation_id)}() for {operation_id}"
    call = describe(**arguments(describe))
    assert call.method == method, operation_id
    assert path_pattern(template).match(call.path), (operation_id, call.path, template)
    name, many = declared_model(op)
    if name is not None:
        assert isinstance(call.parse, core.ModelParser), f"{operation_id} answers {name}, read as raw data"
        assert (call.parse.name, call.parse.many) == (name, many), operation_id
        assert hasattr(models, name), f"app.client.models has no {name}: run `make openapi`"
    if method == "GET":
        assert call.idempotent, f"{operation_id} is a read: it should be retried"


def _recording() -> tuple[list[httpx.Request], Any]:
    seen: list[httpx.Request] = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        return httpx.Response(418, json={"title": "I'm a teapot", "status": 418, "detail": "recorded"},
                              headers={"Content-Type": "application/problem+json"})
    return seen, handler


@pytest.mark.parametrize("operation_id", sorted(OPERATIONS))
def test_each_operation_has_a_sync_and_an_async_method_sending_it(operation_id: str) -> None:
    name = snake(operation_id)
    sync, aio = getattr(ResonanceClient, name, None), getattr(AsyncResonanceClient, name, None)
    assert sync is not None, f"ResonanceClient has no {name}() for {operation_id}"
    assert aio is not None, f"AsyncResonanceClient has no {name}() for {operation_id}"
    assert inspect.iscoroutinefunction(aio), f"AsyncResonanceClient.{name} is not async"
    assert list(inspect.signature(sync).parameters) == list(inspect.signature(aio).parameters), name
    method, template, _ = OPERATIONS[operation_id]
    args = arguments(sync)

    seen, handler = _recording()
    with ResonanceClient("http://svc", transport=httpx.MockTransport(handler), retry=NO_RETRIES) as client, \
            pytest.raises(ResonanceError):
        getattr(client, name)(**args)

    async def run_async() -> None:
        async with AsyncResonanceClient("http://svc", transport=httpx.MockTransport(handler),
                                        retry=NO_RETRIES) as client:
            await getattr(client, name)(**args)

    with pytest.raises(ResonanceError):
        asyncio.run(run_async())
    assert len(seen) == 2
    for request in seen:
        assert request.method == method and path_pattern(template).match(request.url.path), (name, request.url)
    assert seen[0].url == seen[1].url and seen[0].content == seen[1].content
