"""What the sync and async clients share: settings, the retry rule, the bodies and :class:`Call`.

Every operation of openapi/openapi.json is described once, in :mod:`app.client._endpoints`, as a
function named after its ``operationId`` in snake case returning a :class:`Call` (method, path,
query, body, whether a retry is safe, and how to read the answer); :class:`~app.client.ResonanceClient`
and :class:`~app.client.AsyncResonanceClient` only send it. Answers are read into the models of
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


def float_list(values: Iterable[float] | str) -> list[Any]:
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










def stream_item(line: bytes | str) -> m.Estimate | m.Problem:
    """One NDJSON line or WebSocket message of the service: an estimate or a problem document."""
    data = json.loads(line)
    if isinstance(data, dict) and "state" in data and "applied" in data:
        return model_class("Estimate").model_validate(data)  # type: ignore[return-value]
    return model_class("Problem").model_validate(data)  # type: ignore[return-value]


def segment(value: str) -> str:
    """``value`` quoted as one path segment (a ``/`` in an id stays inside it)."""
    return quote(str(value), safe="")


def read_none(_: httpx.Response) -> None:
    """The reading of an answer without a body."""
    return None


def read_text(response: httpx.Response) -> str:
    """The answer as text (metrics, a DOT or GraphML drawing)."""
    return response.text


def read_bytes(response: httpx.Response) -> bytes:
    """The answer as bytes (an ``.xfmv`` export)."""
    return response.content


def read_json(response: httpx.Response) -> Any:
    """The answer as plain JSON data (the OpenAPI document)."""
    return response.json()


def csv_param(values: Iterable[Any] | str | None) -> str | None:
    """A query parameter of several values, comma-separated (a string is sent as it is)."""
    if values is None or isinstance(values, str):
        return values
    return ",".join(str(v) for v in values)


def paging(limit: int, offset: int) -> dict[str, Any]:
    """The ``limit`` and ``offset`` query parameters of a list."""
    return {"limit": limit, "offset": offset}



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
    return str(url.copy_with(scheme=scheme, path=url.path.rstrip("/") + f"/v1/assets/{segment(asset_id)}/stream"))


def ws_message(x: MeasurementLike) -> str:
    return json.dumps(measurement_dict(x), separators=(",", ":"))
