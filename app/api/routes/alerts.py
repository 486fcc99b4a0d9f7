"""``/v1/alert-rules``, ``/v1/events`` and ``/v1/alerts``: rules on risk, the event feed, open alerts
(docs/alerts.md)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Path, Query, Response, status

from app.api.deps import CallerDep, SessionDep, TenantDep
from app.api.openapi_extras import operation_id
from app.api.problems import located_in, problem_responses
from app.schemas.alerts import (
    AcknowledgementIn,
    AlertEventPublic,
    AlertEventsPublic,
    AlertRuleChange,
    AlertRuleIn,
    AlertRulePublic,
    AlertRulesPublic,
    OpenAlert,
    OpenAlertsPublic,
)
from app.schemas.common import Limit, Offset
from app.services import alert_feed as feed
from app.services import alert_rules as rules

router = APIRouter(prefix="/v1/alert-rules", tags=["alerts"], responses=problem_responses(401),
                   generate_unique_id_function=operation_id)
events_router = APIRouter(prefix="/v1", tags=["alerts"], responses=problem_responses(401),
                          generate_unique_id_function=operation_id)

RuleId = Annotated[str, Path(max_length=36, description="The rule's id.")]


@router.post("", status_code=status.HTTP_201_CREATED, response_model=AlertRulePublic,
             summary="Create an alert rule on an asset, a component, a fleet or every asset of the tenant",
             responses=problem_responses(400, 413, 422))
def create_alert_rule(body: AlertRuleIn, session: SessionDep, tenant: TenantDep,
                      response: Response) -> AlertRulePublic:
    with located_in("body"):
        row = rules.create_rule(session, tenant, body)
    response.headers["Location"] = f"/v1/alert-rules/{row.id}"
    return rules.rule_public(row)


@router.get("", response_model=AlertRulesPublic, summary="List the tenant's alert rules",
            responses=problem_responses(422))
def list_alert_rules(session: SessionDep, tenant: TenantDep, limit: Limit = 100,
                     offset: Offset = 0) -> AlertRulesPublic:
    rows, total = rules.list_rules(session, tenant, limit, offset)
    return AlertRulesPublic(items=[rules.rule_public(r) for r in rows], total=total)


@router.get("/{rule_id}", response_model=AlertRulePublic, summary="Read an alert rule",
            responses=problem_responses(404, 422))
def read_alert_rule(rule_id: RuleId, session: SessionDep, tenant: TenantDep) -> AlertRulePublic:
    return rules.rule_public(rules.get_rule(session, tenant, rule_id))


@router.patch("/{rule_id}", response_model=AlertRulePublic,
              summary="Change a rule's condition or hysteresis (e.g. relax its level), or disable or enable it; "
                      "it decides with them from each component's next measurement on",
              responses=problem_responses(400, 404, 413, 422))
def change_alert_rule(rule_id: RuleId, body: AlertRuleChange, session: SessionDep,
                      tenant: TenantDep) -> AlertRulePublic:
    return rules.rule_public(rules.change_rule(session, tenant, rule_id, body))


@router.delete("/{rule_id}", status_code=status.HTTP_204_NO_CONTENT,
               summary="Delete an alert rule; the alerts it holds open are cleared",
               responses=problem_responses(404, 422))
def delete_alert_rule(rule_id: RuleId, session: SessionDep, tenant: TenantDep) -> Response:
    rules.delete_rule(session, tenant, rule_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


#: The feed's ``after``: a position (digits) or an event id.
CURSOR_PATTERN = r"^([0-9]{0,18}|[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12})$"


@events_router.get("/events", response_model=AlertEventsPublic,
                   summary="The feed of raised and cleared alerts, oldest first, by cursor",
                   responses=problem_responses(404, 422))
def list_alert_events(
    session: SessionDep, tenant: TenantDep,
    after: Annotated[str | None, Query(pattern=CURSOR_PATTERN, max_length=36,
                                       description="Read the events after this: a page's `next`, an event's "
                                                   "`position`, or an event's `id`.")] = None,
    asset: Annotated[str | None, Query(max_length=36, description="Only this asset's events.")] = None,
    type: Annotated[Literal["raised", "cleared"] | None, Query(description="Only this type.")] = None,
    limit: Limit = 100,
) -> AlertEventsPublic:
    rows, cursor, more = feed.list_events(session, tenant, after, asset, type, limit)
    return AlertEventsPublic(items=[AlertEventPublic(**feed.event_public(r)) for r in rows], next=cursor,
                             more=more)


@events_router.get("/alerts", response_model=OpenAlertsPublic,
                   summary="The alerts open now: rules raised and not cleared, per asset and component",
                   responses=problem_responses(422))
def list_open_alerts(
    session: SessionDep, tenant: TenantDep,
    asset: Annotated[str | None, Query(max_length=36, description="Only this asset's alerts.")] = None,
) -> OpenAlertsPublic:
    items = [feed.open_alert_public(e) for e in feed.open_alerts(session, tenant, asset)]
    return OpenAlertsPublic(items=items, total=len(items))


@events_router.post("/alerts/{event_id}/ack", response_model=OpenAlert,
                    summary="Acknowledge an open alert, by the id of the event that raised it",
                    responses=problem_responses(404, 409, 422))
def acknowledge_alert(event_id: Annotated[str, Path(max_length=36, description="The raising event's id.")],
                      session: SessionDep, caller: CallerDep, body: AcknowledgementIn | None = None) -> OpenAlert:
    """The first acknowledgement stands (a repeat answers it again); the alert stays open until its
    rule clears it, and a new raise of the rule is a new alert to acknowledge."""
    note = body.note if body is not None else None
    return feed.open_alert_public(feed.acknowledge(session, caller.tenant, caller.key_name, event_id, note))
