"""What the sync and async clients share: settings, the retry rule, and one description per endpoint.

Every operation of openapi/openapi.json is described once, as a function named after its
``operationId`` in snake case returning a :class:`Call` (method, path, query, body, whether a
retry is safe, and how to read the answer); :class:`~app.client.ResonanceClient` and
:class:`~app.client.AsyncResonanceClient` only send it. Answers are read into the models of
:mod:`app.client.models` (generated from the document), imported on the first answer read so
that importing the client stays cheap.
"""

from __future__ import annotations

import json
import os
import random
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Generic, TypeAlias, TypeVar
from urllib.parse import quote

import httpx

from app.client.errors import ResonanceError, UnexpectedAnswer

if TYPE_CHECKING:
    from pydantic import BaseModel

    from app.client import models as m

T = TypeVar("T")

DEFAULT_URL = "http://127.0.0.1:8000"
URL_ENV = "RESONANCE_URL"
KEY_ENV = "RESONANCE_API_KEY"
#: connect, write and pool limits; reads get longer, as a replay or a large batch takes seconds
DEFAULT_TIMEOUT = httpx.Timeout(60.0, connect=5.0)
NDJSON = "application/x-ndjson"
JSON = "application/json"
PROBLEM_MEDIA = "application/problem+json"

if TYPE_CHECKING:
    #: a request body: a model of :mod:`app.client.models` (only the fields set are sent) or a mapping (as it is)
    Body: TypeAlias = BaseModel | Mapping[str, Any]
    MeasurementLike: TypeAlias = m.MeasurementIn | Mapping[str, Any]
    LoadRecordLike: TypeAlias = m.LoadRecordIn | Mapping[str, Any]
    LoadLike: TypeAlias = m.LoadConfig | Mapping[str, Any]
    DutyBlockLike: TypeAlias = m.DutyBlockIn | Mapping[str, Any]
    #: a renewal's crack: ``(mean, sd)`` in metres, a ``CrackPrior`` (only the fields set) or a mapping
    CrackLike: TypeAlias = tuple[float, float | None] | m.CrackPrior | Mapping[str, Any]
else:  # pydantic is imported with the first answer read, not with the client
    Body = MeasurementLike = LoadRecordLike = LoadLike = DutyBlockLike = CrackLike = Any


def normalise_url(url: str) -> str:
    """The service's base URL: ``http://`` is assumed when no scheme is given (``localhost:8000``);
    any scheme but http and https is a ``ValueError`` (it could never be reached)."""
    text = url.strip()
    if "://" not in text:
        text = "http://" + text
    scheme = text.split("://", 1)[0].lower()
    if scheme not in ("http", "https"):
        raise ValueError(f"unsupported URL scheme {scheme!r} in {url!r}: the service's URL starts with "
                         "http:// or https:// (e.g. http://localhost:8000)")
    try:
        host = httpx.URL(text).host
    except httpx.InvalidURL as exc:
        raise ValueError(f"{url!r} is not a URL ({exc}); e.g. http://localhost:8000") from None
    if not host:
        raise ValueError(f"no host in the URL {url!r} (e.g. http://localhost:8000)")
    return text.rstrip("/")


def resolve_url(url: str | None) -> str:
    return normalise_url(url or os.environ.get(URL_ENV) or DEFAULT_URL)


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
    decided per call: reads (forecasts too), replays, and measurement and load-record posts
    in which every item carries a client ``id`` (see docs/client.md). A call that could not
    even connect sent nothing, so it is retried whatever it is.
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


@dataclass(frozen=True)
class RetryNotice:
    """What a client is about to retry, handed to its ``on_retry`` callback before the wait.

    ``attempt`` counts the retries (1 for the first), ``retries`` is the policy's limit;
    ``error`` is the connection error, or ``status`` the 503, that made the attempt fail;
    ``answered`` says whether the service has answered this client at all before (a refused
    connection then means a restart, not a service that is not there).
    """

    method: str
    path: str
    attempt: int
    retries: int
    delay_s: float
    error: Exception | None
    status: int | None
    answered: bool

    @property
    def not_sent(self) -> bool:
        """The attempt failed before anything was sent (refused, unresolvable, connect timeout)."""
        return isinstance(self.error, NOT_SENT)

    def describe(self) -> str:
        why = f"HTTP {self.status}" if self.status is not None else (str(self.error) or type(self.error).__name__)
        return (f"{self.method} {self.path}: {why}; retry {self.attempt} of {self.retries} "
                f"in {self.delay_s:.1f} s")


#: ``on_retry(notice)``: called before each retry; returning ``False`` gives up at once
RetryHook = Callable[[RetryNotice], "bool | None"]

#: connection failures before anything could be sent: retrying repeats nothing
NOT_SENT = (httpx.ConnectError, httpx.ConnectTimeout, httpx.PoolTimeout)
#: connection failures that may have happened after the request reached the service
MAYBE_SENT = (httpx.ReadError, httpx.WriteError, httpx.RemoteProtocolError, httpx.WriteTimeout)


class Retrier:
    """Decides, attempt after attempt, whether a call is tried again and after how long.

    Shared by the sync and async clients (which only sleep differently). It also remembers
    whether the service has answered at all, for :class:`RetryNotice`'s ``answered``.
    """

    def __init__(self, policy: RetryPolicy, on_retry: RetryHook | None = None) -> None:
        self.policy, self.on_retry = policy, on_retry
        self.answered = False

    def wait(self, call: Call[Any], attempt: int, response: httpx.Response | None,
             error: Exception | None) -> float | None:
        """Seconds to wait before the next attempt, or ``None``: the attempt's outcome stands."""
        if response is not None:
            self.answered = True
            if response.status_code != 503 or not call.idempotent or 503 in call.ok_statuses:
                return None
        elif not isinstance(error, NOT_SENT) and not call.idempotent:
            return None
        if attempt >= self.policy.retries:
            return None
        delay = self.policy.delay(attempt, response)
        if self.on_retry is not None:
            notice = RetryNotice(call.method, call.path, attempt + 1, self.policy.retries, delay, error,
                                 response.status_code if response is not None else None, self.answered)
            if self.on_retry(notice) is False:
                return None
        return delay


def dump(body: Body) -> Any:
    """A request body as JSON-ready data: a model with only the fields its caller set (so a
    default the service would fill in differently, say from a fleet, is not sent), a mapping as it is."""
    if hasattr(body, "model_dump"):
        return body.model_dump(mode="json", exclude_unset=True, by_alias=True)
    return dict(body)


def measurement_dict(m: MeasurementLike) -> dict[str, Any]:
    data = dump(m)
    if not isinstance(data, dict):
        raise TypeError(f"a measurement is a mapping or a MeasurementIn, not {type(m).__name__}")
    return data


def item_dict(item: Any, what: str) -> dict[str, Any]:
    """One item of a list body (a load record, a duty block, a load) as :func:`dump` sends it:
    a model with only the fields set, a mapping as it is; anything else is a ``TypeError``."""
    if not hasattr(item, "model_dump") and not isinstance(item, Mapping):
        raise TypeError(f"a {what} is a mapping or a model of app.client.models, not {type(item).__name__}")
    data = dump(item)
    if not isinstance(data, dict):
        raise TypeError(f"a {what} is a mapping or a model of app.client.models, not {type(item).__name__}")
    return data


def _floats(values: Iterable[float] | str) -> list[Any]:
    """Quantiles for a JSON body: a list as given, or ``"0.05,0.5,0.95"`` (as ``read_asset_rul`` takes
    them) split into numbers (a piece that is not one is a ``ValueError``)."""
    if isinstance(values, str):
        return [float(v) for v in values.split(",")]
    return list(values)


def crack_dict(crack: CrackLike) -> dict[str, Any]:
    """A renewal's ``crack_m``: ``(mean, sd)`` as ``{"mean", "sd"}`` (``sd`` None: left to the service,
    which takes 0), a model with only the fields set, a
    mapping as it is; anything else is a ``TypeError``."""
    if isinstance(crack, tuple | list):
        if len(crack) != 2:
            raise TypeError(f"a crack as a tuple is (mean, sd) in metres, not {len(crack)} values")
        mean, sd = crack
        return {"mean": mean} if sd is None else {"mean": mean, "sd": sd}
    return item_dict(crack, "crack (crack_m)")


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


def model_class(name: str) -> type[BaseModel]:
    """A model of :mod:`app.client.models` by name (the module is imported on first use)."""
    from app.client import models

    cls = getattr(models, name, None)
    if cls is None:
        raise LookupError(f"app.client.models has no model {name!r}: regenerate it (make openapi)")
    return cls


@dataclass(frozen=True)
class ModelParser:
    """Reads an answer into the named model of :mod:`app.client.models`, or a list of them."""

    name: str
    many: bool = False

    def __call__(self, response: httpx.Response) -> Any:
        cls = model_class(self.name)
        try:
            if not self.many:
                return cls.model_validate_json(response.content)
            data = response.json()
            if not isinstance(data, list):
                raise ValueError(f"expected a JSON array, got {type(data).__name__}")
            return [cls.model_validate(item) for item in data]
        except ValueError as exc:  # pydantic's ValidationError, or a body that is not JSON
            raise UnexpectedAnswer(f"list[{self.name}]" if self.many else self.name, exc) from exc


def model(name: str) -> ModelParser:
    return ModelParser(name)


def model_list(name: str) -> ModelParser:
    return ModelParser(name, many=True)


def _none(_: httpx.Response) -> None:
    return None


def _text(response: httpx.Response) -> str:
    return response.text


def _bytes(response: httpx.Response) -> bytes:
    return response.content


def _json(response: httpx.Response) -> Any:
    return response.json()


def stream_item(line: bytes | str) -> m.Estimate | m.Problem:
    """One NDJSON line or WebSocket message of the service: an estimate or a problem document."""
    data = json.loads(line)
    if isinstance(data, dict) and "state" in data and "applied" in data:
        return model_class("Estimate").model_validate(data)  # type: ignore[return-value]
    return model_class("Problem").model_validate(data)  # type: ignore[return-value]


def _seg(value: str) -> str:
    return quote(str(value), safe="")


def _csv(values: Iterable[Any] | str | None) -> str | None:
    if values is None or isinstance(values, str):
        return values
    return ",".join(str(v) for v in values)


def _paging(limit: int, offset: int) -> dict[str, Any]:
    return {"limit": limit, "offset": offset}


# --- the endpoints -------------------------------------------------------------------------
# Each function returns the Call of one operation and is named after its operationId
# (tests/client/test_coverage.py checks them against openapi/openapi.json).

# service
def healthz() -> Call[m.Health]:
    return Call("GET", "/healthz", model("Health"), idempotent=True)


def readyz() -> Call[m.Readiness]:
    # a 503 here is an answer (not ready), not an outage to wait out
    return Call("GET", "/readyz", model("Readiness"), idempotent=True, ok_statuses=(503,))


def metrics() -> Call[str]:
    return Call("GET", "/metrics", _text, headers={"Accept": "text/plain"}, idempotent=True)


def openapi() -> Call[dict[str, Any]]:
    return Call("GET", "/openapi.json", _json, idempotent=True)


# systems
def create_system(definition: Body) -> Call[m.SystemCreated]:
    return Call("POST", "/v1/systems", model("SystemCreated"), json=dump(definition))


def list_systems(limit: int = 50, offset: int = 0) -> Call[m.SystemsPublic]:
    return Call("GET", "/v1/systems", model("SystemsPublic"), params=_paging(limit, offset), idempotent=True)


def read_system(system_id: str, revision: int | None = None) -> Call[m.SystemPublic]:
    return Call("GET", f"/v1/systems/{_seg(system_id)}", model("SystemPublic"), params={"revision": revision},
                idempotent=True)


def revise_system(system_id: str, definition: Body) -> Call[m.SystemRevised]:
    # not retried: a repeat would store one more revision
    return Call("PUT", f"/v1/systems/{_seg(system_id)}", model("SystemRevised"), json=dump(definition))


def list_system_revisions(system_id: str, limit: int = 50, offset: int = 0) -> Call[m.SystemRevisionsPublic]:
    return Call("GET", f"/v1/systems/{_seg(system_id)}/revisions", model("SystemRevisionsPublic"),
                params=_paging(limit, offset), idempotent=True)


def delete_system(system_id: str) -> Call[None]:
    return Call("DELETE", f"/v1/systems/{_seg(system_id)}", _none)


def read_system_coupling(system_id: str, revision: int | None = None) -> Call[m.CouplingPublic]:
    return Call("GET", f"/v1/systems/{_seg(system_id)}/coupling", model("CouplingPublic"),
                params={"revision": revision}, idempotent=True)


def read_system_graph(system_id: str, format: str = "json", revision: int | None = None) -> Call[Any]:
    parse: Callable[[httpx.Response], Any] = model("GraphPublic") if format == "json" else _text
    return Call("GET", f"/v1/systems/{_seg(system_id)}/graph", parse,
                params={"format": format, "revision": revision}, headers={"Accept": "*/*"}, idempotent=True)


def read_system_allocation(system_id: str, budget: int,
                           units: Iterable[str] | str | None = None) -> Call[m.AllocationPublic]:
    return Call("GET", f"/v1/systems/{_seg(system_id)}/allocation", model("AllocationPublic"),
                params={"budget": budget, "units": _csv(units)}, idempotent=True)


def import_system(xfmv: bytes, options: Mapping[str, Any] | None = None, filename: str = "model.xfmv",
                  system_id: str | None = None) -> Call[Any]:
    """A new system (``SystemImported``), or with ``system_id`` that system's next revision
    (``SystemRevisedImported``)."""
    answer = model("SystemImported") if system_id is None else model("SystemRevisedImported")
    params = None if system_id is None else {"system_id": system_id}
    if options is None:
        return Call("POST", "/v1/systems/import", answer, params=params, content=xfmv,
                    headers={"Content-Type": "application/xml"})
    files = {"file": (filename, xfmv, "application/xml"),
             "options": ("options.json", json.dumps(dict(options)).encode(), JSON)}
    return Call("POST", "/v1/systems/import", answer, params=params, files=files)


def export_system(system_id: str, revision: int | None = None) -> Call[bytes]:
    return Call("GET", f"/v1/systems/{_seg(system_id)}/export", _bytes,
                params={"format": "xfmv", "revision": revision},
                headers={"Accept": f"application/xml, {PROBLEM_MEDIA}"}, idempotent=True)


# assets
def create_asset(body: Body) -> Call[m.AssetPublic]:
    return Call("POST", "/v1/assets", model("AssetPublic"), json=dump(body))


def list_assets(limit: int = 50, offset: int = 0) -> Call[m.AssetsPublic]:
    return Call("GET", "/v1/assets", model("AssetsPublic"), params=_paging(limit, offset), idempotent=True)


def read_assets_summary(horizon_cycles: float | None = None, limit: int = 50, offset: int = 0,
                        label: Sequence[str] = (), exclude_label: Sequence[str] = ()) -> Call[m.AssetSummaries]:
    params = {"horizon_cycles": horizon_cycles, "label": list(label) or None,
              "exclude_label": list(exclude_label) or None, **_paging(limit, offset)}
    return Call("GET", "/v1/assets/summary", model("AssetSummaries"), params=params, idempotent=True)


def read_asset(asset_id: str) -> Call[m.AssetPublic]:
    return Call("GET", f"/v1/assets/{_seg(asset_id)}", model("AssetPublic"), idempotent=True)


def change_asset(asset_id: str, labels: Sequence[str]) -> Call[m.AssetPublic]:
    # not retried, as every other PATCH
    return Call("PATCH", f"/v1/assets/{_seg(asset_id)}", model("AssetPublic"), json={"labels": list(labels)})


def delete_asset(asset_id: str) -> Call[None]:
    return Call("DELETE", f"/v1/assets/{_seg(asset_id)}", _none)


def read_asset_state(asset_id: str) -> Call[m.AssetState]:
    return Call("GET", f"/v1/assets/{_seg(asset_id)}/state", model("AssetState"), idempotent=True)


def read_asset_rul(asset_id: str, component: str | None = None,
                   quantiles: Iterable[float] | str | None = None, horizon_cycles: float | None = None,
                   mode: str | None = None) -> Call[m.AssetRul]:
    params = {"component": component, "quantiles": _csv(quantiles), "horizon_cycles": horizon_cycles,
              "mode": mode}
    return Call("GET", f"/v1/assets/{_seg(asset_id)}/rul", model("AssetRul"), params=params, idempotent=True)


def read_asset_history(asset_id: str, component: str | None = None, limit: int = 1000,
                       offset: int = 0, life: int | None = None) -> Call[m.HistoryPublic]:
    return Call("GET", f"/v1/assets/{_seg(asset_id)}/history", model("HistoryPublic"),
                params={"component": component, "life": life, **_paging(limit, offset)}, idempotent=True)


def replay_asset(asset_id: str) -> Call[m.AssetState]:
    # a replay rebuilds the sessions from what is stored: repeating it gives the same state
    return Call("POST", f"/v1/assets/{_seg(asset_id)}/replay", model("AssetState"), idempotent=True)


# components: rebinding, renewals and life records (SPEC §8)
def _component_path(asset_id: str, component: str) -> str:
    return f"/v1/assets/{_seg(asset_id)}/components/{_seg(component)}"


def patch_component(asset_id: str, component: str, unit_id: str | None,
                    system_id: str | None = None) -> Call[m.ComponentRebound]:
    # unit_id is always sent (null unbinds); system_id only when given. Not retried, as every PATCH
    body: dict[str, Any] = {"unit_id": unit_id}
    if system_id is not None:
        body["system_id"] = system_id
    return Call("PATCH", _component_path(asset_id, component), model("ComponentRebound"), json=body)


def post_renewal(asset_id: str, component: str, cycles: float, kind: str, crack_m: CrackLike,
                 note: str | None = None) -> Call[m.RenewalStored]:
    # the service answers the same renewal (cycles and content) again as a duplicate, and one with
    # other content at those cycles as a 409: a repeat stores nothing twice, so it is retried
    body: dict[str, Any] = {"cycles": cycles, "kind": kind, "crack_m": crack_dict(crack_m)}
    if note is not None:
        body["note"] = note
    return Call("POST", f"{_component_path(asset_id, component)}/renewals", model("RenewalStored"), json=body,
                idempotent=True)


def list_renewals(asset_id: str, component: str) -> Call[m.LifeRecordsPublic]:
    return Call("GET", f"{_component_path(asset_id, component)}/renewals", model("LifeRecordsPublic"),
                idempotent=True)


def delete_renewal(asset_id: str, component: str, record_id: int) -> Call[m.RenewalStored]:
    return Call("DELETE", f"{_component_path(asset_id, component)}/renewals/{int(record_id)}",
                model("RenewalStored"))


def list_life_records(asset_id: str, component: str) -> Call[m.LifeRecordsPublic]:
    return Call("GET", f"{_component_path(asset_id, component)}/life-records", model("LifeRecordsPublic"),
                idempotent=True)


# measurements
def post_measurements(asset_id: str, measurements: Iterable[MeasurementLike]) -> Call[m.MeasurementsApplied]:
    items = [measurement_dict(x) for x in measurements]
    return Call("POST", f"/v1/assets/{_seg(asset_id)}/measurements", model("MeasurementsApplied"),
                json={"measurements": items}, idempotent=all_have_ids(items))


def stream_measurements(asset_id: str, chunk: Sequence[Mapping[str, Any]]) -> Call[None]:
    """One NDJSON request of a stream (the answer is read line by line by the client)."""
    return Call("POST", f"/v1/assets/{_seg(asset_id)}/measurements", _none, content=ndjson_body(chunk),
                headers={"Content-Type": NDJSON}, idempotent=all_have_ids(chunk))


def list_measurements(asset_id: str, component: str | None = None, include_retracted: bool = False,
                      limit: int = 100, offset: int = 0, life: int | None = None) -> Call[m.MeasurementsPublic]:
    params = {"component": component, "include_retracted": "true" if include_retracted else None, "life": life,
              **_paging(limit, offset)}
    return Call("GET", f"/v1/assets/{_seg(asset_id)}/measurements", model("MeasurementsPublic"),
                params=params, idempotent=True)


def list_measurement_changes(asset_id: str, limit: int = 100, offset: int = 0) -> Call[m.MeasurementChangesPublic]:
    return Call("GET", f"/v1/assets/{_seg(asset_id)}/measurement-changes", model("MeasurementChangesPublic"),
                params=_paging(limit, offset), idempotent=True)


def retract_measurement(asset_id: str, seq: int) -> Call[m.MeasurementChanged]:
    return Call("DELETE", f"/v1/assets/{_seg(asset_id)}/measurements/{int(seq)}", model("MeasurementChanged"))


def correct_measurement(asset_id: str, seq: int, value: float | None = None, sigma_m: float | None = None,
                        force: bool = False) -> Call[m.MeasurementChanged]:
    if value is None and sigma_m is None:
        raise ValueError("a correction gives a value, a sigma_m or both")
    body: dict[str, Any] = {k: v for k, v in (("value", value), ("sigma_m", sigma_m)) if v is not None}
    if force:
        body["force"] = True
    return Call("PATCH", f"/v1/assets/{_seg(asset_id)}/measurements/{int(seq)}", model("MeasurementChanged"),
                json=body)


# loads (SPEC §7, docs/duty.md)
def post_loads(asset_id: str, loads: Iterable[LoadRecordLike]) -> Call[m.LoadsApplied]:
    # as a measurement post: retried only when every record carries an id. Without one the service
    # still counts a repeat (same component, cycles and load) as a duplicate, but a record moved by a
    # PATCH in the meantime would be stored again; with its id it is a duplicate or a 409
    items = [item_dict(x, "load record") for x in loads]
    return Call("POST", f"/v1/assets/{_seg(asset_id)}/loads", model("LoadsApplied"),
                json={"loads": items}, idempotent=all_have_ids(items))


def list_loads(asset_id: str, component: str | None = None, limit: int = 100,
               offset: int = 0) -> Call[m.LoadRecordsPublic]:
    return Call("GET", f"/v1/assets/{_seg(asset_id)}/loads", model("LoadRecordsPublic"),
                params={"component": component, **_paging(limit, offset)}, idempotent=True)


def patch_load(asset_id: str, record_id: int, cycles: float | None = None, load: LoadLike | None = None,
               stress_ratio: float | None = None) -> Call[m.LoadsApplied]:
    if cycles is None and load is None and stress_ratio is None:
        raise ValueError("a load record's change gives cycles, a load, a stress_ratio or several")
    body: dict[str, Any] = {}
    if cycles is not None:
        body["cycles"] = cycles
    if load is not None:
        body["load"] = item_dict(load, "load")
    if stress_ratio is not None:
        body["stress_ratio"] = stress_ratio
    return Call("PATCH", f"/v1/assets/{_seg(asset_id)}/loads/{int(record_id)}", model("LoadsApplied"), json=body)


def delete_load(asset_id: str, record_id: int) -> Call[m.LoadsApplied]:
    return Call("DELETE", f"/v1/assets/{_seg(asset_id)}/loads/{int(record_id)}", model("LoadsApplied"))


def post_forecast(asset_id: str, future_duty: Iterable[DutyBlockLike],
                  quantiles: Iterable[float] | str | None = None, horizon_cycles: float | None = None,
                  component: str | None = None, mode: str | None = None) -> Call[m.AssetRul]:
    # only what the caller gave is sent: the service's defaults (quantiles 0.05, 0.5, 0.95;
    # quadrature) stay the service's. A forecast stores nothing, so a repeat is a read: retried
    body: dict[str, Any] = {"future_duty": [item_dict(b, "duty block") for b in future_duty]}
    if quantiles is not None:
        body["quantiles"] = _floats(quantiles)
    for name, value in (("horizon_cycles", horizon_cycles), ("component", component), ("mode", mode)):
        if value is not None:
            body[name] = value
    return Call("POST", f"/v1/assets/{_seg(asset_id)}/forecasts", model("AssetRul"), json=body, idempotent=True)


# fleets
def fit_fleet_prior(name: str, settings: Body | None = None, wait: bool = True) -> Call[m.FleetFitPublic]:
    return Call("POST", f"/v1/fleets/{_seg(name)}/prior", model("FleetFitPublic"),
                json=dump(settings) if settings is not None else None,
                params={"wait": None if wait else "false"})


def read_fleet_prior(name: str) -> Call[m.FleetFitPublic]:
    return Call("GET", f"/v1/fleets/{_seg(name)}/prior", model("FleetFitPublic"), idempotent=True)


def read_fleet_fit(name: str, fit_id: str) -> Call[m.FleetFitPublic]:
    return Call("GET", f"/v1/fleets/{_seg(name)}/prior/fits/{_seg(fit_id)}", model("FleetFitPublic"),
                idempotent=True)


def list_fleets(limit: int = 50, offset: int = 0) -> Call[m.FleetsPublic]:
    return Call("GET", "/v1/fleets", model("FleetsPublic"), params=_paging(limit, offset), idempotent=True)


# alerts
def create_alert_rule(body: Body) -> Call[m.AlertRulePublic]:
    return Call("POST", "/v1/alert-rules", model("AlertRulePublic"), json=dump(body))


def list_alert_rules(limit: int = 100, offset: int = 0) -> Call[m.AlertRulesPublic]:
    return Call("GET", "/v1/alert-rules", model("AlertRulesPublic"), params=_paging(limit, offset),
                idempotent=True)


def read_alert_rule(rule_id: str) -> Call[m.AlertRulePublic]:
    return Call("GET", f"/v1/alert-rules/{_seg(rule_id)}", model("AlertRulePublic"), idempotent=True)


def change_alert_rule(rule_id: str, body: Body) -> Call[m.AlertRulePublic]:
    # a repeat would set the same condition again, but the rule re-decides from the next
    # measurement on: not retried, as every other PATCH
    return Call("PATCH", f"/v1/alert-rules/{_seg(rule_id)}", model("AlertRulePublic"), json=dump(body))


def delete_alert_rule(rule_id: str) -> Call[None]:
    return Call("DELETE", f"/v1/alert-rules/{_seg(rule_id)}", _none)


def list_alert_events(after: str | None = None, asset: str | None = None, type: str | None = None,
                      limit: int = 100) -> Call[m.AlertEventsPublic]:
    return Call("GET", "/v1/events", model("AlertEventsPublic"),
                params={"after": after, "asset": asset, "type": type, "limit": limit}, idempotent=True)


def list_open_alerts(asset: str | None = None) -> Call[m.OpenAlertsPublic]:
    return Call("GET", "/v1/alerts", model("OpenAlertsPublic"), params={"asset": asset}, idempotent=True)


def acknowledge_alert(event_id: str, note: str | None = None) -> Call[m.OpenAlert]:
    # the first acknowledgement stands, so a repeat answers the same: safe to retry
    return Call("POST", f"/v1/alerts/{_seg(event_id)}/ack", model("OpenAlert"),
                json=None if note is None else {"note": note}, idempotent=True)


# webhooks
def create_webhook(body: Body) -> Call[m.WebhookPublic]:
    return Call("POST", "/v1/webhooks", model("WebhookPublic"), json=dump(body))


def list_webhooks(limit: int = 100, offset: int = 0) -> Call[m.WebhooksPublic]:
    return Call("GET", "/v1/webhooks", model("WebhooksPublic"), params=_paging(limit, offset), idempotent=True)


def read_webhook(webhook_id: str) -> Call[m.WebhookPublic]:
    return Call("GET", f"/v1/webhooks/{_seg(webhook_id)}", model("WebhookPublic"), idempotent=True)


def delete_webhook(webhook_id: str) -> Call[None]:
    return Call("DELETE", f"/v1/webhooks/{_seg(webhook_id)}", _none)


def list_webhook_deliveries(webhook_id: str, limit: int = 100, offset: int = 0) -> Call[m.WebhookDeliveriesPublic]:
    return Call("GET", f"/v1/webhooks/{_seg(webhook_id)}/deliveries", model("WebhookDeliveriesPublic"),
                params=_paging(limit, offset), idempotent=True)


# --- bodies of the streaming calls -----------------------------------------------------------

def ndjson_chunks(measurements: Iterable[MeasurementLike], size: int) -> Iterable[list[dict[str, Any]]]:
    """Measurements in lists of at most ``size``, as dicts."""
    chunk: list[dict[str, Any]] = []
    for x in measurements:
        chunk.append(measurement_dict(x))
        if len(chunk) >= size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def ndjson_body(chunk: Sequence[Mapping[str, Any]]) -> bytes:
    return b"".join(json.dumps(dict(x), separators=(",", ":")).encode() + b"\n" for x in chunk)


def ws_url(base_url: str, asset_id: str) -> str:
    url = httpx.URL(base_url)
    scheme = "wss" if url.scheme == "https" else "ws"
    return str(url.copy_with(scheme=scheme, path=url.path.rstrip("/") + f"/v1/assets/{_seg(asset_id)}/stream"))


def ws_message(x: MeasurementLike) -> str:
    return json.dumps(measurement_dict(x), separators=(",", ":"))
