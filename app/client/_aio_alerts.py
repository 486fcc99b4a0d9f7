"""The fleet, alert and webhook operations of :class:`~app.client.AsyncResonanceClient`
(docs/client.md), a base of it so that ``aio.py`` stays one page; each method sends the
:class:`~app.client._core.Call` of :mod:`app.client._endpoints` named after it."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Literal, TypeVar

from app.client import _core as c
from app.client import _endpoints as ops
from app.client.feed import FeedCursor, advance

if TYPE_CHECKING:
    from app.client import models as m

T = TypeVar("T")


class AsyncFleetAlertCalls:
    """The fleet, alert and webhook operations of :class:`~app.client.AsyncResonanceClient`."""

    async def send(self, call: c.Call[T]) -> T:
        """Send ``call`` and read its answer: :meth:`AsyncResonanceClient.send`."""
        raise NotImplementedError

    # --- fleets ------------------------------------------------------------------------------
    async def fit_fleet_prior(self, name: str, settings: c.Body | None = None, wait: bool = True) -> m.FleetFitPublic:
        """Fit the fleet's prior: the fit (201), or a running one (202) to follow with
        :meth:`wait_for_fleet_fit`. Not retried: every post starts a fit."""
        return await self.send(ops.fit_fleet_prior(name, settings, wait))

    async def read_fleet_prior(self, name: str) -> m.FleetFitPublic:
        return await self.send(ops.read_fleet_prior(name))

    async def read_fleet_fit(self, name: str, fit_id: str) -> m.FleetFitPublic:
        return await self.send(ops.read_fleet_fit(name, fit_id))

    async def wait_for_fleet_fit(self, fit: m.FleetFitPublic, timeout_s: float = 300.0,
                           poll_s: float = 0.5) -> m.FleetFitPublic:
        """Poll a fit until it is no longer running (``TimeoutError`` after ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        while fit.status == "running":
            if time.monotonic() > deadline:
                raise TimeoutError(f"fit {fit.id} of fleet {fit.fleet} still running after {timeout_s} s")
            await asyncio.sleep(poll_s)
            fit = await self.read_fleet_fit(fit.fleet, fit.id)
        return fit

    async def list_fleets(self, limit: int = 50, offset: int = 0) -> m.FleetsPublic:
        return await self.send(ops.list_fleets(limit, offset))

    # --- alerts ------------------------------------------------------------------------------
    async def create_alert_rule(self, body: c.Body) -> m.AlertRulePublic:
        """``POST /v1/alert-rules`` (a dict or an ``AlertRuleIn``). Not retried: a repeat makes a second rule."""
        return await self.send(ops.create_alert_rule(body))

    async def list_alert_rules(self, limit: int = 100, offset: int = 0) -> m.AlertRulesPublic:
        return await self.send(ops.list_alert_rules(limit, offset))

    async def read_alert_rule(self, rule_id: str) -> m.AlertRulePublic:
        return await self.send(ops.read_alert_rule(rule_id))

    async def change_alert_rule(self, rule_id: str, body: c.Body) -> m.AlertRulePublic:
        """``PATCH /v1/alert-rules/{id}``: a new condition and/or hysteresis. Not retried."""
        return await self.send(ops.change_alert_rule(rule_id, body))

    async def delete_alert_rule(self, rule_id: str) -> None:
        """Delete a rule; the alerts it holds open are cleared. Not retried."""
        await self.send(ops.delete_alert_rule(rule_id))

    async def list_alert_events(self, after: str | None = None, asset: str | None = None,
                          type: Literal["raised", "cleared"] | None = None, limit: int = 100) -> m.AlertEventsPublic:
        """One page of the event feed, oldest first, after the cursor ``after`` (see :meth:`poll_events`)."""
        return await self.send(ops.list_alert_events(after, asset, type, limit))

    async def poll_events(self, cursor: FeedCursor | None = None, asset: str | None = None,
                    type: Literal["raised", "cleared"] | None = None,
                    limit: int = 100) -> tuple[FeedCursor, Sequence[m.AlertEventPublic]]:
        """Read the feed once from ``cursor``: the new cursor and the events after it
        (:mod:`app.client.feed`). Poll again with the new cursor, at once when it moved."""
        cursor = cursor if cursor is not None else FeedCursor()
        return advance(cursor, await self.list_alert_events(cursor.after, asset, type, limit))

    async def list_open_alerts(self, asset: str | None = None) -> m.OpenAlertsPublic:
        """The alerts open now: rules raised and not cleared, per asset and component."""
        return await self.send(ops.list_open_alerts(asset))

    async def acknowledge_alert(self, event_id: str, note: str | None = None) -> m.OpenAlert:
        """Acknowledge the open alert raised by the event ``event_id`` (the first acknowledgement stands)."""
        return await self.send(ops.acknowledge_alert(event_id, note))

    # --- webhooks ------------------------------------------------------------------------------
    async def create_webhook(self, body: c.Body) -> m.WebhookPublic:
        """``POST /v1/webhooks`` (``url``, ``secret``, ``events``). Not retried: a repeat registers it twice."""
        return await self.send(ops.create_webhook(body))

    async def list_webhooks(self, limit: int = 100, offset: int = 0) -> m.WebhooksPublic:
        return await self.send(ops.list_webhooks(limit, offset))

    async def read_webhook(self, webhook_id: str) -> m.WebhookPublic:
        return await self.send(ops.read_webhook(webhook_id))

    async def delete_webhook(self, webhook_id: str) -> None:
        """Delete a webhook and its pending deliveries. Not retried."""
        await self.send(ops.delete_webhook(webhook_id))

    async def list_webhook_deliveries(self, webhook_id: str, limit: int = 100,
                                offset: int = 0) -> m.WebhookDeliveriesPublic:
        return await self.send(ops.list_webhook_deliveries(webhook_id, limit, offset))
