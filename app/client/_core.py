"""What the sync and async clients share: settings, the retry rule, and one description per endpoint.

Every endpoint is described once, as a :class:`Call` (method, path, query, body, whether a
retry is safe, and how to read the answer); :class:`~app.client.ResonanceClient` and
:class:`~app.client.AsyncResonanceClient` only send it.
"""

from __future__ import annotations

import json
import os
import random
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Generic, TypeVar
from urllib.parse import quote

import httpx
from pydantic import BaseModel

from app.client.errors import ResonanceError
from app.schemas.assets import (
    AssetCreate,
    AssetPublic,
    AssetRul,
    AssetsPublic,
    AssetState,
    Estimate,
    HistoryPublic,
    MeasurementChanged,
    MeasurementChangesPublic,
    MeasurementCorrection,
    MeasurementIn,
    MeasurementsApplied,
    MeasurementsPublic,
)
from app.schemas.fleets import FleetFitPublic, FleetsPublic
from app.schemas.systems import (
    AllocationPublic,
    CouplingPublic,
    GraphPublic,
    SystemCreated,
    SystemImported,
    SystemPublic,
    SystemsPublic,
)

if TYPE_CHECKING:
    from app.api.problems import Problem
    from app.api.routes.health import Health, Readiness

T = TypeVar("T")

DEFAULT_URL = "http://127.0.0.1:8000"
URL_ENV = "RESONANCE_URL"
KEY_ENV = "RESONANCE_API_KEY"
#: connect, write and pool limits; reads get longer, as a replay or a large batch takes seconds
DEFAULT_TIMEOUT = httpx.Timeout(60.0, connect=5.0)
NDJSON = "application/x-ndjson"
JSON = "application/json"

Body = BaseModel | Mapping[str, Any]
MeasurementLike = MeasurementIn | Mapping[str, Any]


PROBLEM_MEDIA = "application/problem+json"


def resolve_url(url: str | None) -> str:
    return (url or os.environ.get(URL_ENV) or DEFAULT_URL).rstrip("/")


def resolve_key(api_key: str | None) -> str | None:
    return api_key if api_key is not None else (os.environ.get(KEY_ENV) or None)


def base_headers(api_key: str | None) -> dict[str, str]:
    headers = {"Accept": f"{JSON}, {PROBLEM_MEDIA}"}
    if api_key:
        headers["Authorization"] = f"Bearer {api_key}"
    return headers


@dataclass(frozen=True)
class RetryPolicy:
    """How often and how long to retry a call that is safe to repeat.

    A call is retried after a connection error (refused, reset, broken before the answer)
    and after a 503, at most ``retries`` times, waiting ``backoff_s · 2**k`` seconds before
    the k-th retry (capped at ``max_backoff_s``, with up to a quarter of random jitter; a
    503's ``Retry-After`` in seconds is honoured within the cap). Which calls are safe is
    decided per call: reads, replays, and measurement posts in which every measurement
    carries a client ``id`` (see docs/client.md). A call that could not even connect sent
    nothing, so it is retried whatever it is.
    """

    retries: int = 5
    backoff_s: float = 0.25
    max_backoff_s: float = 8.0

    def delay(self, attempt: int, response: httpx.Response | None = None) -> float:
        wait = min(self.max_backoff_s, self.backoff_s * (2 ** attempt))
        if response is not None:
            after = response.headers.get("retry-after", "")
            if after.strip().isdigit():
                wait = min(self.max_backoff_s, max(wait, float(after)))
        return wait * (1.0 + random.random() / 4)


NO_RETRIES = RetryPolicy(retries=0)

#: connection failures before anything could be sent: retrying repeats nothing
NOT_SENT = (httpx.ConnectError, httpx.ConnectTimeout, httpx.PoolTimeout)
#: connection failures that may have happened after the request reached the service
MAYBE_SENT = (httpx.ReadError, httpx.WriteError, httpx.RemoteProtocolError, httpx.WriteTimeout)


def dump(body: Body) -> Any:
    """A request body as JSON-ready data: a pydantic model as the API reads it, a mapping as it is."""
    if isinstance(body, BaseModel):
        return body.model_dump(mode="json", exclude_none=True)
    return dict(body)


def measurement_dict(m: MeasurementLike) -> dict[str, Any]:
    if isinstance(m, BaseModel):
        data = m.model_dump(mode="json", exclude_none=True)
        if not data.get("force"):
            data.pop("force", None)
        return data
    return dict(m)


def all_have_ids(items: Sequence[Mapping[str, Any]]) -> bool:
    """Whether a post of these measurements may be retried: each carries a client id."""
    return bool(items) and all(isinstance(m.get("id"), str) and m.get("id") for m in items)


@dataclass
class Call(Generic[T]):
    """One request to the service and how to read its answer."""

    method: str
    path: str
    parse: Callable[[httpx.Response], T]
    params: dict[str, Any] | None = None
    json: Any = None
    content: bytes | None = None
    files: dict[str, Any] | None = None
    headers: dict[str, str] = field(default_factory=dict)
    #: whether the call may be repeated after a possibly-delivered attempt (connection lost, 503)
    idempotent: bool = False
    #: answers that are not errors although not 2xx (readyz's 503)
    ok_statuses: tuple[int, ...] = ()

    def request_kwargs(self) -> dict[str, Any]:
        kwargs: dict[str, Any] = {"headers": self.headers}
        if self.params:
            kwargs["params"] = {k: v for k, v in self.params.items() if v is not None}
        if self.json is not None:
            kwargs["json"] = self.json
        if self.content is not None:
            kwargs["content"] = self.content
        if self.files is not None:
            kwargs["files"] = self.files
        return kwargs


def check(response: httpx.Response, ok: tuple[int, ...] = ()) -> httpx.Response:
    """The response itself when it succeeded; :class:`ResonanceError` otherwise."""
    if response.is_success or response.status_code in ok:
        return response
    raise ResonanceError.from_response(response)


def model(cls: type[T]) -> Callable[[httpx.Response], T]:
    def parse(response: httpx.Response) -> T:
        return cls.model_validate_json(response.content)  # type: ignore[attr-defined]
    return parse


def _none(_: httpx.Response) -> None:
    return None


def _text(response: httpx.Response) -> str:
    return response.text


def _bytes(response: httpx.Response) -> bytes:
    return response.content


def _json(response: httpx.Response) -> Any:
    return response.json()


def _health(response: httpx.Response) -> Health:
    from app.api.routes.health import Health
    return Health.model_validate_json(response.content)


def _readiness(response: httpx.Response) -> Readiness:
    from app.api.routes.health import Readiness
    return Readiness.model_validate_json(response.content)


def problem_model(data: Mapping[str, Any]) -> Problem:
    from app.api.problems import Problem
    return Problem.model_validate(dict(data))


def stream_item(line: bytes | str) -> Estimate | Problem:
    """One NDJSON line or WebSocket message of the service: an estimate or a problem document."""
    data = json.loads(line)
    if isinstance(data, dict) and "state" in data and "applied" in data:
        return Estimate.model_validate(data)
    return problem_model(data)


def _seg(value: str) -> str:
    return quote(str(value), safe="")


def _csv(values: Iterable[Any] | str | None) -> str | None:
    if values is None or isinstance(values, str):
        return values
    return ",".join(str(v) for v in values)


# --- the endpoints -------------------------------------------------------------------------
# Each function returns the Call of one operation (named after its operationId).

def healthz() -> Call[Health]:
    return Call("GET", "/healthz", _health, idempotent=True)


def readyz() -> Call[Readiness]:
    # a 503 here is an answer (not ready), not an outage to wait out
    return Call("GET", "/readyz", _readiness, idempotent=True, ok_statuses=(503,))


def metrics() -> Call[str]:
    return Call("GET", "/metrics", _text, headers={"Accept": "text/plain"}, idempotent=True)


def openapi() -> Call[dict[str, Any]]:
    return Call("GET", "/openapi.json", _json, idempotent=True)


def create_system(definition: Body) -> Call[SystemCreated]:
    return Call("POST", "/v1/systems", model(SystemCreated), json=dump(definition))


def list_systems(limit: int = 50, offset: int = 0) -> Call[SystemsPublic]:
    return Call("GET", "/v1/systems", model(SystemsPublic), params={"limit": limit, "offset": offset},
                idempotent=True)


def read_system(system_id: str) -> Call[SystemPublic]:
    return Call("GET", f"/v1/systems/{_seg(system_id)}", model(SystemPublic), idempotent=True)


def delete_system(system_id: str) -> Call[None]:
    return Call("DELETE", f"/v1/systems/{_seg(system_id)}", _none)


def read_system_coupling(system_id: str) -> Call[CouplingPublic]:
    return Call("GET", f"/v1/systems/{_seg(system_id)}/coupling", model(CouplingPublic), idempotent=True)


def read_system_graph(system_id: str, format: str = "json") -> Call[Any]:
    parse: Callable[[httpx.Response], Any] = model(GraphPublic) if format == "json" else _text
    return Call("GET", f"/v1/systems/{_seg(system_id)}/graph", parse, params={"format": format},
                headers={"Accept": "*/*"}, idempotent=True)


def read_system_allocation(system_id: str, budget: int,
                           units: Iterable[str] | str | None = None) -> Call[AllocationPublic]:
    return Call("GET", f"/v1/systems/{_seg(system_id)}/allocation", model(AllocationPublic),
                params={"budget": budget, "units": _csv(units)}, idempotent=True)


def import_system(xfmv: bytes, options: Mapping[str, Any] | None = None,
                  filename: str = "model.xfmv") -> Call[SystemImported]:
    if options is None:
        return Call("POST", "/v1/systems/import", model(SystemImported), content=xfmv,
                    headers={"Content-Type": "application/xml"})
    files = {"file": (filename, xfmv, "application/xml"),
             "options": ("options.json", json.dumps(dict(options)).encode(), JSON)}
    return Call("POST", "/v1/systems/import", model(SystemImported), files=files)


def export_system(system_id: str) -> Call[bytes]:
    return Call("GET", f"/v1/systems/{_seg(system_id)}/export", _bytes, params={"format": "xfmv"},
                headers={"Accept": f"application/xml, {PROBLEM_MEDIA}"}, idempotent=True)


def create_asset(body: AssetCreate | Mapping[str, Any]) -> Call[AssetPublic]:
    return Call("POST", "/v1/assets", model(AssetPublic), json=dump(body))


def list_assets(limit: int = 50, offset: int = 0) -> Call[AssetsPublic]:
    return Call("GET", "/v1/assets", model(AssetsPublic), params={"limit": limit, "offset": offset},
                idempotent=True)


def read_asset(asset_id: str) -> Call[AssetPublic]:
    return Call("GET", f"/v1/assets/{_seg(asset_id)}", model(AssetPublic), idempotent=True)


def delete_asset(asset_id: str) -> Call[None]:
    return Call("DELETE", f"/v1/assets/{_seg(asset_id)}", _none)


def read_asset_state(asset_id: str) -> Call[AssetState]:
    return Call("GET", f"/v1/assets/{_seg(asset_id)}/state", model(AssetState), idempotent=True)


def read_asset_rul(asset_id: str, component: str | None = None,
                   quantiles: Iterable[float] | str | None = None, horizon_cycles: float | None = None,
                   mode: str | None = None) -> Call[AssetRul]:
    params = {"component": component, "quantiles": _csv(quantiles), "horizon_cycles": horizon_cycles,
              "mode": mode}
    return Call("GET", f"/v1/assets/{_seg(asset_id)}/rul", model(AssetRul), params=params, idempotent=True)


def read_asset_history(asset_id: str, component: str | None = None, limit: int = 1000,
                       offset: int = 0) -> Call[HistoryPublic]:
    return Call("GET", f"/v1/assets/{_seg(asset_id)}/history", model(HistoryPublic),
                params={"component": component, "limit": limit, "offset": offset}, idempotent=True)


def replay_asset(asset_id: str) -> Call[AssetState]:
    # a replay rebuilds the sessions from what is stored: repeating it gives the same state
    return Call("POST", f"/v1/assets/{_seg(asset_id)}/replay", model(AssetState), idempotent=True)


def post_measurements(asset_id: str, measurements: Iterable[MeasurementLike]) -> Call[MeasurementsApplied]:
    items = [measurement_dict(m) for m in measurements]
    return Call("POST", f"/v1/assets/{_seg(asset_id)}/measurements", model(MeasurementsApplied),
                json={"measurements": items}, idempotent=all_have_ids(items))


def list_measurements(asset_id: str, component: str | None = None, include_retracted: bool = False,
                      limit: int = 100, offset: int = 0) -> Call[MeasurementsPublic]:
    params = {"component": component, "include_retracted": "true" if include_retracted else None,
              "limit": limit, "offset": offset}
    return Call("GET", f"/v1/assets/{_seg(asset_id)}/measurements", model(MeasurementsPublic),
                params=params, idempotent=True)


def list_measurement_changes(asset_id: str, limit: int = 100, offset: int = 0) -> Call[MeasurementChangesPublic]:
    return Call("GET", f"/v1/assets/{_seg(asset_id)}/measurement-changes", model(MeasurementChangesPublic),
                params={"limit": limit, "offset": offset}, idempotent=True)


def retract_measurement(asset_id: str, seq: int) -> Call[MeasurementChanged]:
    return Call("DELETE", f"/v1/assets/{_seg(asset_id)}/measurements/{int(seq)}", model(MeasurementChanged))


def correct_measurement(asset_id: str, seq: int, value: float | None = None, sigma_m: float | None = None,
                        force: bool = False) -> Call[MeasurementChanged]:
    body = MeasurementCorrection.model_validate(
        {k: v for k, v in {"value": value, "sigma_m": sigma_m, "force": force}.items() if v is not None})
    return Call("PATCH", f"/v1/assets/{_seg(asset_id)}/measurements/{int(seq)}", model(MeasurementChanged),
                json=body.model_dump(mode="json", exclude_none=True))


def fit_fleet_prior(name: str, settings: Body | None = None, wait: bool = True) -> Call[FleetFitPublic]:
    return Call("POST", f"/v1/fleets/{_seg(name)}/prior", model(FleetFitPublic),
                json=dump(settings) if settings is not None else None,
                params={"wait": None if wait else "false"})


def read_fleet_prior(name: str) -> Call[FleetFitPublic]:
    return Call("GET", f"/v1/fleets/{_seg(name)}/prior", model(FleetFitPublic), idempotent=True)


def read_fleet_fit(name: str, fit_id: str) -> Call[FleetFitPublic]:
    return Call("GET", f"/v1/fleets/{_seg(name)}/prior/fits/{_seg(fit_id)}", model(FleetFitPublic),
                idempotent=True)


def list_fleets(limit: int = 50, offset: int = 0) -> Call[FleetsPublic]:
    return Call("GET", "/v1/fleets", model(FleetsPublic), params={"limit": limit, "offset": offset},
                idempotent=True)


def ndjson_chunks(measurements: Iterable[MeasurementLike], size: int) -> Iterable[list[dict[str, Any]]]:
    """Measurements in lists of at most ``size``, as dicts."""
    chunk: list[dict[str, Any]] = []
    for m in measurements:
        chunk.append(measurement_dict(m))
        if len(chunk) >= size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def ndjson_body(chunk: Sequence[Mapping[str, Any]]) -> bytes:
    return b"".join(json.dumps(m, separators=(",", ":")).encode() + b"\n" for m in chunk)


def ws_url(base_url: str, asset_id: str) -> str:
    url = httpx.URL(base_url)
    scheme = "wss" if url.scheme == "https" else "ws"
    return str(url.copy_with(scheme=scheme, path=url.path.rstrip("/") + f"/v1/assets/{_seg(asset_id)}/stream"))


def ws_message(m: MeasurementLike) -> str:
    return json.dumps(measurement_dict(m), separators=(",", ":"))
