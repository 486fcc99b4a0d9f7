"""One description per endpoint: every operation of openapi/openapi.json as a function named after
its ``operationId`` in snake case returning a :class:`~app.client._core.Call`, which the sync and the
async client send (tests/client/test_coverage.py checks them against the document).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import httpx

if TYPE_CHECKING:
    from app.client import models as m

from app.client._core import (
    JSON,
    NDJSON,
    PROBLEM_MEDIA,
    Body,
    Call,
    CrackLike,
    DutyBlockLike,
    LoadLike,
    LoadRecordLike,
    MeasurementLike,
    all_have_ids,
    crack_dict,
    csv_param,
    dump,
    float_list,
    item_dict,
    measurement_dict,
    model,
    ndjson_body,
    paging,
    read_bytes,
    read_json,
    read_none,
    read_text,
    segment,
)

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
    return Call("GET", "/metrics", read_text, headers={"Accept": "text/plain"}, idempotent=True)


def openapi() -> Call[dict[str, Any]]:
    return Call("GET", "/openapi.json", read_json, idempotent=True)


# systems
def create_system(definition: Body) -> Call[m.SystemCreated]:
    return Call("POST", "/v1/systems", model("SystemCreated"), json=dump(definition))


def list_systems(limit: int = 50, offset: int = 0) -> Call[m.SystemsPublic]:
    return Call("GET", "/v1/systems", model("SystemsPublic"), params=paging(limit, offset), idempotent=True)


def read_system(system_id: str, revision: int | None = None) -> Call[m.SystemPublic]:
    return Call("GET", f"/v1/systems/{segment(system_id)}", model("SystemPublic"), params={"revision": revision},
                idempotent=True)


def revise_system(system_id: str, definition: Body) -> Call[m.SystemRevised]:
    # not retried: a repeat would store one more revision
    return Call("PUT", f"/v1/systems/{segment(system_id)}", model("SystemRevised"), json=dump(definition))


def list_system_revisions(system_id: str, limit: int = 50, offset: int = 0) -> Call[m.SystemRevisionsPublic]:
    return Call("GET", f"/v1/systems/{segment(system_id)}/revisions", model("SystemRevisionsPublic"),
                params=paging(limit, offset), idempotent=True)


def delete_system(system_id: str) -> Call[None]:
    return Call("DELETE", f"/v1/systems/{segment(system_id)}", read_none)


def read_system_coupling(system_id: str, revision: int | None = None) -> Call[m.CouplingPublic]:
    return Call("GET", f"/v1/systems/{segment(system_id)}/coupling", model("CouplingPublic"),
                params={"revision": revision}, idempotent=True)


def read_system_graph(system_id: str, format: str = "json", revision: int | None = None) -> Call[Any]:
    parse: Callable[[httpx.Response], Any] = model("GraphPublic") if format == "json" else read_text
    return Call("GET", f"/v1/systems/{segment(system_id)}/graph", parse,
                params={"format": format, "revision": revision}, headers={"Accept": "*/*"}, idempotent=True)


def read_system_allocation(system_id: str, budget: int,
                           units: Iterable[str] | str | None = None) -> Call[m.AllocationPublic]:
    return Call("GET", f"/v1/systems/{segment(system_id)}/allocation", model("AllocationPublic"),
                params={"budget": budget, "units": csv_param(units)}, idempotent=True)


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
    return Call("GET", f"/v1/systems/{segment(system_id)}/export", read_bytes,
                params={"format": "xfmv", "revision": revision},
                headers={"Accept": f"application/xml, {PROBLEM_MEDIA}"}, idempotent=True)


# assets
def create_asset(body: Body) -> Call[m.AssetPublic]:
    return Call("POST", "/v1/assets", model("AssetPublic"), json=dump(body))


def list_assets(limit: int = 50, offset: int = 0) -> Call[m.AssetsPublic]:
    return Call("GET", "/v1/assets", model("AssetsPublic"), params=paging(limit, offset), idempotent=True)


def read_assets_summary(horizon_cycles: float | None = None, limit: int = 50, offset: int = 0,
                        label: Sequence[str] = (), exclude_label: Sequence[str] = ()) -> Call[m.AssetSummaries]:
    params = {"horizon_cycles": horizon_cycles, "label": list(label) or None,
              "exclude_label": list(exclude_label) or None, **paging(limit, offset)}
    return Call("GET", "/v1/assets/summary", model("AssetSummaries"), params=params, idempotent=True)


def read_asset(asset_id: str) -> Call[m.AssetPublic]:
    return Call("GET", f"/v1/assets/{segment(asset_id)}", model("AssetPublic"), idempotent=True)


def change_asset(asset_id: str, labels: Sequence[str]) -> Call[m.AssetPublic]:
    # not retried, as every other PATCH
    return Call("PATCH", f"/v1/assets/{segment(asset_id)}", model("AssetPublic"), json={"labels": list(labels)})


def delete_asset(asset_id: str) -> Call[None]:
    return Call("DELETE", f"/v1/assets/{segment(asset_id)}", read_none)


def read_asset_state(asset_id: str) -> Call[m.AssetState]:
    return Call("GET", f"/v1/assets/{segment(asset_id)}/state", model("AssetState"), idempotent=True)


def read_asset_rul(asset_id: str, component: str | None = None,
                   quantiles: Iterable[float] | str | None = None, horizon_cycles: float | None = None,
                   mode: str | None = None) -> Call[m.AssetRul]:
    params = {"component": component, "quantiles": csv_param(quantiles), "horizon_cycles": horizon_cycles,
              "mode": mode}
    return Call("GET", f"/v1/assets/{segment(asset_id)}/rul", model("AssetRul"), params=params, idempotent=True)


def read_asset_history(asset_id: str, component: str | None = None, limit: int = 1000,
                       offset: int = 0, life: int | None = None) -> Call[m.HistoryPublic]:
    return Call("GET", f"/v1/assets/{segment(asset_id)}/history", model("HistoryPublic"),
                params={"component": component, "life": life, **paging(limit, offset)}, idempotent=True)


def replay_asset(asset_id: str) -> Call[m.AssetState]:
    # a replay rebuilds the sessions from what is stored: repeating it gives the same state
    return Call("POST", f"/v1/assets/{segment(asset_id)}/replay", model("AssetState"), idempotent=True)


# components: rebinding, renewals and life records (SPEC §8)
def _component_path(asset_id: str, component: str) -> str:
    return f"/v1/assets/{segment(asset_id)}/components/{segment(component)}"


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
    return Call("POST", f"/v1/assets/{segment(asset_id)}/measurements", model("MeasurementsApplied"),
                json={"measurements": items}, idempotent=all_have_ids(items))


def stream_measurements(asset_id: str, chunk: Sequence[Mapping[str, Any]]) -> Call[None]:
    """One NDJSON request of a stream (the answer is read line by line by the client)."""
    return Call("POST", f"/v1/assets/{segment(asset_id)}/measurements", read_none, content=ndjson_body(chunk),
                headers={"Content-Type": NDJSON}, idempotent=all_have_ids(chunk))


def list_measurements(asset_id: str, component: str | None = None, include_retracted: bool = False,
                      limit: int = 100, offset: int = 0, life: int | None = None) -> Call[m.MeasurementsPublic]:
    params = {"component": component, "include_retracted": "true" if include_retracted else None, "life": life,
              **paging(limit, offset)}
    return Call("GET", f"/v1/assets/{segment(asset_id)}/measurements", model("MeasurementsPublic"),
                params=params, idempotent=True)


def list_measurement_changes(asset_id: str, limit: int = 100, offset: int = 0) -> Call[m.MeasurementChangesPublic]:
    return Call("GET", f"/v1/assets/{segment(asset_id)}/measurement-changes", model("MeasurementChangesPublic"),
                params=paging(limit, offset), idempotent=True)


def retract_measurement(asset_id: str, seq: int) -> Call[m.MeasurementChanged]:
    return Call("DELETE", f"/v1/assets/{segment(asset_id)}/measurements/{int(seq)}", model("MeasurementChanged"))


def correct_measurement(asset_id: str, seq: int, value: float | None = None, sigma_m: float | None = None,
                        force: bool = False) -> Call[m.MeasurementChanged]:
    if value is None and sigma_m is None:
        raise ValueError("a correction gives a value, a sigma_m or both")
    body: dict[str, Any] = {k: v for k, v in (("value", value), ("sigma_m", sigma_m)) if v is not None}
    if force:
        body["force"] = True
    return Call("PATCH", f"/v1/assets/{segment(asset_id)}/measurements/{int(seq)}", model("MeasurementChanged"),
                json=body)


# loads (SPEC §7, docs/duty.md)
def post_loads(asset_id: str, loads: Iterable[LoadRecordLike]) -> Call[m.LoadsApplied]:
    # as a measurement post: retried only when every record carries an id. Without one the service
    # still counts a repeat (same component, cycles and load) as a duplicate, but a record moved by a
    # PATCH in the meantime would be stored again; with its id it is a duplicate or a 409
    items = [item_dict(x, "load record") for x in loads]
    return Call("POST", f"/v1/assets/{segment(asset_id)}/loads", model("LoadsApplied"),
                json={"loads": items}, idempotent=all_have_ids(items))


def list_loads(asset_id: str, component: str | None = None, limit: int = 100,
               offset: int = 0) -> Call[m.LoadRecordsPublic]:
    return Call("GET", f"/v1/assets/{segment(asset_id)}/loads", model("LoadRecordsPublic"),
                params={"component": component, **paging(limit, offset)}, idempotent=True)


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
    return Call("PATCH", f"/v1/assets/{segment(asset_id)}/loads/{int(record_id)}", model("LoadsApplied"), json=body)


def delete_load(asset_id: str, record_id: int) -> Call[m.LoadsApplied]:
    return Call("DELETE", f"/v1/assets/{segment(asset_id)}/loads/{int(record_id)}", model("LoadsApplied"))


def post_forecast(asset_id: str, future_duty: Iterable[DutyBlockLike],
                  quantiles: Iterable[float] | str | None = None, horizon_cycles: float | None = None,
                  component: str | None = None, mode: str | None = None) -> Call[m.AssetRul]:
    # only what the caller gave is sent: the service's defaults (quantiles 0.05, 0.5, 0.95;
    # quadrature) stay the service's. A forecast stores nothing, so a repeat is a read: retried
    body: dict[str, Any] = {"future_duty": [item_dict(b, "duty block") for b in future_duty]}
    if quantiles is not None:
        body["quantiles"] = float_list(quantiles)
    for name, value in (("horizon_cycles", horizon_cycles), ("component", component), ("mode", mode)):
        if value is not None:
            body[name] = value
    return Call("POST", f"/v1/assets/{segment(asset_id)}/forecasts", model("AssetRul"), json=body, idempotent=True)


# fleets
def fit_fleet_prior(name: str, settings: Body | None = None, wait: bool = True) -> Call[m.FleetFitPublic]:
    return Call("POST", f"/v1/fleets/{segment(name)}/prior", model("FleetFitPublic"),
                json=dump(settings) if settings is not None else None,
                params={"wait": None if wait else "false"})


def read_fleet_prior(name: str) -> Call[m.FleetFitPublic]:
    return Call("GET", f"/v1/fleets/{segment(name)}/prior", model("FleetFitPublic"), idempotent=True)


def read_fleet_fit(name: str, fit_id: str) -> Call[m.FleetFitPublic]:
    return Call("GET", f"/v1/fleets/{segment(name)}/prior/fits/{segment(fit_id)}", model("FleetFitPublic"),
                idempotent=True)


def list_fleets(limit: int = 50, offset: int = 0) -> Call[m.FleetsPublic]:
    return Call("GET", "/v1/fleets", model("FleetsPublic"), params=paging(limit, offset), idempotent=True)


# alerts
def create_alert_rule(body: Body) -> Call[m.AlertRulePublic]:
    return Call("POST", "/v1/alert-rules", model("AlertRulePublic"), json=dump(body))


def list_alert_rules(limit: int = 100, offset: int = 0) -> Call[m.AlertRulesPublic]:
    return Call("GET", "/v1/alert-rules", model("AlertRulesPublic"), params=paging(limit, offset),
                idempotent=True)


def read_alert_rule(rule_id: str) -> Call[m.AlertRulePublic]:
    return Call("GET", f"/v1/alert-rules/{segment(rule_id)}", model("AlertRulePublic"), idempotent=True)


def change_alert_rule(rule_id: str, body: Body) -> Call[m.AlertRulePublic]:
    # a repeat would set the same condition again, but the rule re-decides from the next
    # measurement on: not retried, as every other PATCH
    return Call("PATCH", f"/v1/alert-rules/{segment(rule_id)}", model("AlertRulePublic"), json=dump(body))


def delete_alert_rule(rule_id: str) -> Call[None]:
    return Call("DELETE", f"/v1/alert-rules/{segment(rule_id)}", read_none)


def list_alert_events(after: str | None = None, asset: str | None = None, type: str | None = None,
                      limit: int = 100) -> Call[m.AlertEventsPublic]:
    return Call("GET", "/v1/events", model("AlertEventsPublic"),
                params={"after": after, "asset": asset, "type": type, "limit": limit}, idempotent=True)


def list_open_alerts(asset: str | None = None) -> Call[m.OpenAlertsPublic]:
    return Call("GET", "/v1/alerts", model("OpenAlertsPublic"), params={"asset": asset}, idempotent=True)


def acknowledge_alert(event_id: str, note: str | None = None) -> Call[m.OpenAlert]:
    # the first acknowledgement stands, so a repeat answers the same: safe to retry
    return Call("POST", f"/v1/alerts/{segment(event_id)}/ack", model("OpenAlert"),
                json=None if note is None else {"note": note}, idempotent=True)


# webhooks
def create_webhook(body: Body) -> Call[m.WebhookPublic]:
    return Call("POST", "/v1/webhooks", model("WebhookPublic"), json=dump(body))


def list_webhooks(limit: int = 100, offset: int = 0) -> Call[m.WebhooksPublic]:
    return Call("GET", "/v1/webhooks", model("WebhooksPublic"), params=paging(limit, offset), idempotent=True)


def read_webhook(webhook_id: str) -> Call[m.WebhookPublic]:
    return Call("GET", f"/v1/webhooks/{segment(webhook_id)}", model("WebhookPublic"), idempotent=True)


def delete_webhook(webhook_id: str) -> Call[None]:
    return Call("DELETE", f"/v1/webhooks/{segment(webhook_id)}", read_none)


def list_webhook_deliveries(webhook_id: str, limit: int = 100, offset: int = 0) -> Call[m.WebhookDeliveriesPublic]:
    return Call("GET", f"/v1/webhooks/{segment(webhook_id)}/deliveries", model("WebhookDeliveriesPublic"),
                params=paging(limit, offset), idempotent=True)
