"""The synchronous client, :class:`ResonanceClient`."""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Literal, Self, TypeVar

import httpx

from app.client import _core as c
from app.client import _endpoints as ops
from app.client._sync_alerts import FleetAlertCalls
from app.client._sync_systems import SystemCalls
from app.client.errors import (
    ResonanceConnectionError,
    ResonanceError,
    WebSocketUnavailable,
)

if TYPE_CHECKING:
    from app.client import models as m

T = TypeVar("T")


class ResonanceClient(SystemCalls, FleetAlertCalls):
    """A typed client of the Resonance service over httpx (one connection pool; use it as a
    context manager or call :meth:`close`).

    ``base_url`` and ``api_key`` default to ``RESONANCE_URL`` (else ``http://127.0.0.1:8000``;
    ``http://`` is assumed when the URL names no scheme) and ``RESONANCE_API_KEY``.
    ``timeout`` is an httpx timeout (seconds or ``httpx.Timeout``); ``retry`` the
    :class:`~app.client.RetryPolicy` (``NO_RETRIES`` to switch retries off); ``on_retry`` is
    called with a :class:`~app.client.RetryNotice` before each retry (return ``False`` to give
    up instead). Every method returns a model of :mod:`app.client.models` and raises
    :class:`~app.client.ResonanceError` for an error answer and
    :class:`~app.client.ResonanceConnectionError` when the service cannot be reached.
    ``transport`` replaces the network (tests pass an ``httpx.MockTransport``).
    """

    def __init__(self, base_url: str | None = None, api_key: str | None = None, *,
                 timeout: float | httpx.Timeout | None = None, retry: c.RetryPolicy | None = None,
                 on_retry: c.RetryHook | None = None, transport: httpx.BaseTransport | None = None,
                 headers: Mapping[str, str] | None = None) -> None:
        self.base_url = c.resolve_url(base_url)
        self.api_key = c.resolve_key(api_key)
        self.retry = retry if retry is not None else c.RetryPolicy()
        self.timeout = timeout if timeout is not None else c.DEFAULT_TIMEOUT
        self._retrier = c.Retrier(self.retry, on_retry)
        self._http = httpx.Client(base_url=self.base_url, headers={**c.base_headers(self.api_key), **(headers or {})},
                                  timeout=self.timeout, transport=transport)

    # --- plumbing ----------------------------------------------------------------------------
    @property
    def answered(self) -> bool:
        """Whether the service has answered this client at least once (any status)."""
        return self._retrier.answered

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def _send_raw(self, call: c.Call[Any]) -> httpx.Response:
        attempt = 0
        while True:
            response: httpx.Response | None = None
            error: Exception | None = None
            try:
                response = self._http.request(call.method, call.path, **call.request_kwargs())
            except (*c.NOT_SENT, *c.MAYBE_SENT) as exc:
                error = exc
            except httpx.TransportError as exc:
                raise ResonanceConnectionError(self.base_url, exc, attempt + 1) from exc
            wait = self._retrier.wait(call, attempt, response, error)
            if wait is None:
                if response is not None:
                    return response
                raise ResonanceConnectionError(self.base_url, error, attempt + 1) from error  # type: ignore[arg-type]
            time.sleep(wait)
            attempt += 1

    def send(self, call: c.Call[T]) -> T:
        """Send one described call (retrying as its kind allows) and read the answer."""
        return call.parse(c.check(self._send_raw(call), call.ok_statuses))

    # --- the service ---------------------------------------------------------------------------
    def healthz(self) -> m.Health:
        """``GET /healthz``: the process answers."""
        return self.send(ops.healthz())

    def readyz(self) -> m.Readiness:
        """``GET /readyz``: the database is reachable and migrated (a 503 is returned, not raised)."""
        return self.send(ops.readyz())

    def metrics(self) -> str:
        """``GET /metrics``: Prometheus text."""
        return self.send(ops.metrics())

    def openapi(self) -> dict[str, Any]:
        """The service's OpenAPI document."""
        return self.send(ops.openapi())

    # --- assets ------------------------------------------------------------------------------
    def create_asset(self, body: c.Body) -> m.AssetPublic:
        """``POST /v1/assets`` (a dict, or an ``AssetCreate`` of which only the fields set are sent)."""
        return self.send(ops.create_asset(body))

    def list_assets(self, limit: int = 50, offset: int = 0) -> m.AssetsPublic:
        return self.send(ops.list_assets(limit, offset))

    def read_assets_summary(self, horizon_cycles: float | None = None, limit: int = 50,
                          offset: int = 0, label: Sequence[str] = (),
                          exclude_label: Sequence[str] = ()) -> m.AssetSummaries:
        """Every asset's RUL 5 % quantile, median, failure probability within ``horizon_cycles`` (by default
        the median RUL) and driving component, by RUL 5 % quantile ascending; only the assets carrying every
        ``label`` and no ``exclude_label`` (``exclude_label=["test-record"]``: the assets in service)."""
        return self.send(ops.read_assets_summary(horizon_cycles, limit, offset, label, exclude_label))

    def read_asset(self, asset_id: str) -> m.AssetPublic:
        return self.send(ops.read_asset(asset_id))

    def change_asset(self, asset_id: str, labels: Sequence[str]) -> m.AssetPublic:
        """``PATCH /v1/assets/{id}``: the asset's labels from now on (``[]`` removes them). Not retried."""
        return self.send(ops.change_asset(asset_id, labels))

    def delete_asset(self, asset_id: str) -> None:
        """Delete an asset with its measurements. Not retried (see docs/client.md)."""
        self.send(ops.delete_asset(asset_id))

    def read_asset_state(self, asset_id: str) -> m.AssetState:
        return self.send(ops.read_asset_state(asset_id))

    def read_asset_rul(self, asset_id: str, component: str | None = None,
                       quantiles: Iterable[float] | str | None = None, horizon_cycles: float | None = None,
                       mode: Literal["quadrature", "stochastic"] | None = None) -> m.AssetRul:
        return self.send(ops.read_asset_rul(asset_id, component, quantiles, horizon_cycles, mode))

    def read_asset_history(self, asset_id: str, component: str | None = None, limit: int = 1000,
                           offset: int = 0, *, life: int | None = None) -> m.HistoryPublic:
        """The posterior after each applied measurement; with ``life``, of that life only (SPEC §8.2)."""
        return self.send(ops.read_asset_history(asset_id, component, limit, offset, life))

    def replay_asset(self, asset_id: str) -> m.AssetState:
        """Rebuild every session from the stored measurements (retried: a replay is repeatable)."""
        return self.send(ops.replay_asset(asset_id))

    # --- components: rebinding, renewals and life records (SPEC §8) --------------------------------
    def patch_component(self, asset_id: str, component: str, unit_id: str | None,
                        system_id: str | None = None) -> m.ComponentRebound:
        """``PATCH /v1/assets/{id}/components/{c}``: bind the component to ``unit_id`` (``None`` unbinds it),
        with ``system_id`` moving its asset to that system; every bound component of the asset is
        re-identified from its clock on (``reidentified``). ``unit_id`` is always sent, ``system_id``
        only when given. Not retried."""
        return self.send(ops.patch_component(asset_id, component, unit_id, system_id))

    #: :meth:`patch_component` under the name of what it does
    rebind_component = patch_component

    def post_renewal(self, asset_id: str, component: str, cycles: float, kind: Literal["repair", "replace"],
                     crack_m: c.CrackLike, note: str | None = None) -> m.RenewalStored:
        """``POST …/components/{c}/renewals``: a repair or a replacement at ``cycles`` ends the component's
        life and starts the next from a fresh crack ``crack_m`` (``(mean, sd)`` in metres, a ``CrackPrior``
        or a mapping). ``note`` is sent only when given. The same renewal again is answered with
        ``duplicate`` true (so it is retried); other content at those cycles is a 409."""
        return self.send(ops.post_renewal(asset_id, component, cycles, kind, crack_m, note))

    #: :meth:`post_renewal` under a shorter name
    renew = post_renewal

    def list_renewals(self, asset_id: str, component: str) -> m.LifeRecordsPublic:
        """The component's renewals, oldest first."""
        return self.send(ops.list_renewals(asset_id, component))

    def delete_renewal(self, asset_id: str, component: str, record_id: int) -> m.RenewalStored:
        """``DELETE …/renewals/{record_id}``: the component's last renewal, whose life has no reading; the
        component is replayed without it. Not retried (a repeat would be a 404)."""
        return self.send(ops.delete_renewal(asset_id, component, record_id))

    def list_life_records(self, asset_id: str, component: str) -> m.LifeRecordsPublic:
        """The component's life records, renewals and reconfigurations (revisions, rebindings), oldest first."""
        return self.send(ops.list_life_records(asset_id, component))

    # --- measurements ----------------------------------------------------------------------------
    def post_measurements(self, asset_id: str, measurements: Iterable[c.MeasurementLike]) -> m.MeasurementsApplied:
        """A JSON batch (at most 5,000), applied all-or-nothing.

        Retried after a lost connection or a 503 only when every measurement carries a client
        ``id``: the service then recognises a repeat by its id, so a retry can never apply a
        reading twice (it is counted in ``duplicates`` instead).
        """
        return self.send(ops.post_measurements(asset_id, measurements))

    def list_measurements(self, asset_id: str, component: str | None = None, include_retracted: bool = False,
                          limit: int = 100, offset: int = 0, *, life: int | None = None) -> m.MeasurementsPublic:
        """The stored measurements in the order applied; with ``life``, of that life only (SPEC §8.2)."""
        return self.send(ops.list_measurements(asset_id, component, include_retracted, limit, offset, life))

    def iter_measurements(self, asset_id: str, component: str | None = None, include_retracted: bool = False,
                          page: int = 1000, *, life: int | None = None) -> Iterator[m.MeasurementPublic]:
        """Every stored measurement (of life ``life`` when given), page after page, in the order applied."""
        offset = 0
        while True:
            got = self.list_measurements(asset_id, component, include_retracted, page, offset, life=life)
            yield from got.items
            offset += len(got.items)
            if not got.items or offset >= got.total:
                return

    def list_measurement_changes(self, asset_id: str, limit: int = 100,
                                 offset: int = 0) -> m.MeasurementChangesPublic:
        return self.send(ops.list_measurement_changes(asset_id, limit, offset))

    def retract_measurement(self, asset_id: str, seq: int) -> m.MeasurementChanged:
        """``DELETE …/measurements/{seq}``. Not retried (a repeat would be a 409)."""
        return self.send(ops.retract_measurement(asset_id, seq))

    def correct_measurement(self, asset_id: str, seq: int, value: float | None = None,
                            sigma_m: float | None = None, force: bool = False) -> m.MeasurementChanged:
        """``PATCH …/measurements/{seq}`` with a new value, sigma_m or both. Not retried."""
        return self.send(ops.correct_measurement(asset_id, seq, value, sigma_m, force))

    def stream_measurements(self, asset_id: str, measurements: Iterable[c.MeasurementLike], *,
                            chunk_size: int = 100) -> Iterator[m.Estimate | m.Problem]:
        """NDJSON: yields one ``Estimate`` or ``Problem`` per measurement, as applied.

        Each line is applied and committed on its own, and a bad one does not stop the
        others. The measurements go in requests of ``chunk_size`` lines, each answer read
        line by line as the service applies them (httpx sends a body before reading the
        answer, so one endless request could not be read while it is written). For readings
        that arrive one at a time, use :meth:`websocket`. A chunk in which every measurement
        has an ``id`` is sent again after a lost connection; its lines already applied then
        come back as duplicates.
        """
        for chunk in c.ndjson_chunks(measurements, chunk_size):
            yield from self._stream_chunk(ops.stream_measurements(asset_id, chunk))

    def _stream_chunk(self, call: c.Call[None]) -> Iterator[m.Estimate | m.Problem]:
        attempt = 0
        while True:
            try:
                with self._http.stream(call.method, call.path, **call.request_kwargs()) as response:
                    if not response.is_success:
                        response.read()
                        wait = self._retrier.wait(call, attempt, response, None)
                        if wait is None:
                            raise ResonanceError.from_response(response)
                    else:
                        self._retrier.answered = True
                        for line in response.iter_lines():
                            if line.strip():
                                yield c.stream_item(line)
                        return
            except (*c.NOT_SENT, *c.MAYBE_SENT) as exc:
                wait = self._retrier.wait(call, attempt, None, exc)
                if wait is None:
                    raise ResonanceConnectionError(self.base_url, exc, attempt + 1) from exc
            time.sleep(wait)
            attempt += 1

    def websocket(self, asset_id: str, *, open_timeout: float = 10.0) -> MeasurementSocket:
        """``WS /v1/assets/{id}/stream``: ``send`` one measurement, get its estimate or problem.

        Needs the ``websockets`` package (installed with the service's ``uvicorn[standard]``).
        """
        return MeasurementSocket(c.ws_url(self.base_url, asset_id), self.api_key, open_timeout)

    # --- loads and forecasts (SPEC §7, docs/duty.md) ---------------------------------------------
    def post_loads(self, asset_id: str, loads: Iterable[c.LoadRecordLike]) -> m.LoadsApplied:
        """``POST …/loads``: load records (dicts or ``LoadRecordIn``; at most 5,000), stored all or nothing.

        A record the service holds already (the same ``id`` and content, or without an id the same
        component, cycles and load) is counted in ``duplicates``; one that came before a component's
        last reading replays it (``replayed``). Retried after a lost connection or a 503 only when
        every record carries a client ``id``, as a measurement post.
        """
        return self.send(ops.post_loads(asset_id, loads))

    def list_loads(self, asset_id: str, component: str | None = None, limit: int = 100,
                   offset: int = 0) -> m.LoadRecordsPublic:
        """The stored load records, by component and cycles, each with its ``record_id``."""
        return self.send(ops.list_loads(asset_id, component, limit, offset))

    def iter_loads(self, asset_id: str, component: str | None = None,
                   page: int = 1000) -> Iterator[m.LoadRecordPublic]:
        """Every stored load record, page after page, by component and cycles."""
        offset = 0
        while True:
            got = self.list_loads(asset_id, component, page, offset)
            yield from got.items
            offset += len(got.items)
            if not got.items or offset >= got.total:
                return

    def patch_load(self, asset_id: str, record_id: int, cycles: float | None = None,
                   load: c.LoadLike | None = None, stress_ratio: float | None = None) -> m.LoadsApplied:
        """``PATCH …/loads/{record_id}``: the fields given (at least one) replace the stored ones;
        ``load`` is a dict or a ``LoadConfig``. Not retried."""
        return self.send(ops.patch_load(asset_id, record_id, cycles, load, stress_ratio))

    def delete_load(self, asset_id: str, record_id: int) -> m.LoadsApplied:
        """``DELETE …/loads/{record_id}``. Not retried (a repeat would be a 404)."""
        return self.send(ops.delete_load(asset_id, record_id))

    def post_forecast(self, asset_id: str, future_duty: Iterable[c.DutyBlockLike],
                      quantiles: Iterable[float] | str | None = None, horizon_cycles: float | None = None,
                      component: str | None = None,
                      mode: Literal["quadrature", "stochastic"] | None = None) -> m.AssetRul:
        """``POST …/forecasts``: the RUL of :meth:`read_asset_rul` under a planned ``future_duty`` (a list
        of blocks, dicts or ``DutyBlockIn``), from each component's clock. Stores nothing; only the
        options given are sent. Retried, as a read."""
        return self.send(ops.post_forecast(asset_id, future_duty, quantiles, horizon_cycles, component, mode))

    #: :meth:`post_forecast` under a shorter name
    forecast = post_forecast

class MeasurementSocket:
    """A WebSocket to one asset's stream (a context manager): :meth:`send` a measurement and
    receive its ``Estimate`` or ``Problem``; a problem does not close the socket."""

    def __init__(self, url: str, api_key: str | None, open_timeout: float) -> None:
        try:
            from websockets.sync.client import connect
        except ImportError as exc:  # pragma: no cover - websockets comes with uvicorn[standard]
            raise WebSocketUnavailable("the WebSocket helper needs the 'websockets' package "
                                       "(pip install websockets)") from exc
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else None
        try:
            self._connection = connect(url, additional_headers=headers, open_timeout=open_timeout)
            self._ws = self._connection.__enter__()
        except OSError as exc:
            raise ResonanceConnectionError(url, exc, 1) from exc

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(self, measurement: c.MeasurementLike, timeout: float | None = 60.0) -> m.Estimate | m.Problem:
        self._ws.send(c.ws_message(measurement))
        return self.receive(timeout)

    def receive(self, timeout: float | None = 60.0) -> m.Estimate | m.Problem:
        return c.stream_item(self._ws.recv(timeout=timeout))

    def close(self) -> None:
        self._connection.__exit__(None, None, None)
