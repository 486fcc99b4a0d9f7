"""``/v1/webhooks``: signed, at-least-once delivery of alert events (docs/alerts.md).

:data:`payloads` declares what a webhook receives, for the OpenAPI document's ``webhooks``.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Path, Response, status

from app.api.deps import SessionDep, TenantDep
from app.api.openapi_extras import operation_id
from app.api.problems import located_in, problem_responses
from app.schemas.alerts import (
    WebhookDeliveriesPublic,
    WebhookIn,
    WebhookPayload,
    WebhookPublic,
    WebhooksPublic,
)
from app.schemas.common import Limit, Offset
from app.services import webhooks as service

router = APIRouter(prefix="/v1/webhooks", tags=["webhooks"], responses=problem_responses(401),
                   generate_unique_id_function=operation_id)
payloads = APIRouter(generate_unique_id_function=operation_id)

WebhookId = Annotated[str, Path(max_length=36, description="The webhook's id.")]


@router.post("", status_code=status.HTTP_201_CREATED, response_model=WebhookPublic,
             summary="Register a webhook on a host of WEBHOOK_ALLOWED_HOSTS for raised and/or cleared alerts",
             responses=problem_responses(400, 413, 422))
def create_webhook(body: WebhookIn, session: SessionDep, tenant: TenantDep, response: Response) -> WebhookPublic:
    with located_in("body"):
        row = service.create_webhook(session, tenant, body)
    response.headers["Location"] = f"/v1/webhooks/{row.id}"
    return service.webhook_public(row)


@router.get("", response_model=WebhooksPublic, summary="List the tenant's webhooks (secrets are never shown)",
            responses=problem_responses(422))
def list_webhooks(session: SessionDep, tenant: TenantDep, limit: Limit = 100, offset: Offset = 0) -> WebhooksPublic:
    rows, total = service.list_webhooks(session, tenant, limit, offset)
    return WebhooksPublic(items=[service.webhook_public(r) for r in rows], total=total)


@router.get("/{webhook_id}", response_model=WebhookPublic, summary="Read a webhook",
            responses=problem_responses(404, 422))
def read_webhook(webhook_id: WebhookId, session: SessionDep, tenant: TenantDep) -> WebhookPublic:
    return service.webhook_public(service.get_webhook(session, tenant, webhook_id))


@router.delete("/{webhook_id}", status_code=status.HTTP_204_NO_CONTENT,
               summary="Delete a webhook and its pending deliveries", responses=problem_responses(404, 422))
def delete_webhook(webhook_id: WebhookId, session: SessionDep, tenant: TenantDep) -> Response:
    service.delete_webhook(session, tenant, webhook_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get("/{webhook_id}/deliveries", response_model=WebhookDeliveriesPublic,
            summary="The webhook's delivery log: one row per event, its attempts and last answer",
            responses=problem_responses(404, 422))
def list_webhook_deliveries(webhook_id: WebhookId, session: SessionDep, tenant: TenantDep, limit: Limit = 100,
                            offset: Offset = 0) -> WebhookDeliveriesPublic:
    rows, total = service.list_deliveries(session, tenant, webhook_id, limit, offset)
    return WebhookDeliveriesPublic(items=[service.delivery_public(r) for r in rows], total=total)


@payloads.post("alert-event", summary="An alert raised or cleared, posted to each subscribed webhook")
def alert_event(
    body: WebhookPayload,
    x_resonance_signature: Annotated[str, Header(
        description='t=<unix time>,v1=<hex HMAC-SHA256 of "<t>.<raw body>" keyed by the webhook\'s secret>')],
    x_resonance_event_id: Annotated[str, Header(description="The event's id, for de-duplication.")],
) -> None:
    """Answer 2xx to acknowledge; anything else (or no answer within the timeout) is retried with
    exponential backoff. The same event may arrive more than once: de-duplicate by its id."""
