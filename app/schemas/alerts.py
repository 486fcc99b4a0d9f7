"""Alert rules, events and webhooks (docs/alerts.md)."""

from __future__ import annotations

import ipaddress
import re
from datetime import datetime
from typing import Any, Literal
from urllib.parse import urlsplit

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from app.schemas.base import StrictModel
from app.schemas.fleets import FLEET_NAME_PATTERN

EVENT_TYPES = ("raised", "cleared")
ENGINE_EVENTS = ("degenerate", "forced", "robust", "rebuilt")


class FailureProbabilityCondition(StrictModel):
    horizon_cycles: float = Field(gt=0, le=1e12, allow_inf_nan=False,
                                  description="P(failure within this many cycles from now).")
    at_least: float = Field(gt=0, le=1, allow_inf_nan=False, description="Raised at or above this probability.")


class RulQuantileCondition(StrictModel):
    q: float = Field(gt=0, lt=1, allow_inf_nan=False, description="The RUL quantile, e.g. 0.05.")
    at_most: float = Field(gt=0, le=1e12, allow_inf_nan=False, description="Raised at or below this many cycles.")


class CrackMeanCondition(StrictModel):
    at_least: float = Field(gt=0, le=10, allow_inf_nan=False, description="Raised at or above this crack mean (m).")


def _one_of(schema: dict[str, Any]) -> None:
    """The document says what the validator checks: exactly one condition, none of them null."""
    for prop in schema.get("properties", {}).values():
        options = [o for o in prop.pop("anyOf", []) if o.get("type") != "null"]
        if options:
            prop.update(options[0])
        prop.pop("default", None)
    schema["minProperties"] = schema["maxProperties"] = 1


class Condition(StrictModel):
    """Exactly one condition."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=_one_of)

    failure_probability: FailureProbabilityCondition | None = None
    rul_quantile: RulQuantileCondition | None = None
    crack_mean_m: CrackMeanCondition | None = None
    engine_event: Literal["degenerate", "forced", "robust", "rebuilt", "rate_shift"] | None = Field(
        default=None, description="Raised by the measurement that made the engine do this; "
                                  "cleared by the next one that did not. ``rate_shift``: the reading "
                                  "detected an undeclared change of growth rate (``estimator.shift`` on).")

    @model_validator(mode="after")
    def _exactly_one(self) -> Condition:
        given = [name for name in type(self).model_fields if getattr(self, name) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of failure_probability, rul_quantile, crack_mean_m, engine_event")
        return self

    @property
    def kind(self) -> str:
        return next(name for name in type(self).model_fields if getattr(self, name) is not None)


class AlertRuleIn(StrictModel):
    asset_id: str | None = Field(default=None, max_length=36, description="One asset; leave out for every asset.")
    component: str | None = Field(default=None, min_length=1, max_length=64,
                                  description="One component; leave out for every component.")
    fleet: str | None = Field(default=None, min_length=1, max_length=64, pattern=FLEET_NAME_PATTERN,
                              description="Every component of this fleet (instead of asset_id).")
    condition: Condition
    hysteresis: float = Field(default=0.1, ge=0, le=0.5, allow_inf_nan=False,
                              description="A raised rule clears only once its value is this fraction of the "
                                          "level beyond it (below an at_least, above an at_most).")

    @model_validator(mode="after")
    def _one_scope(self) -> AlertRuleIn:
        if self.asset_id is not None and self.fleet is not None:
            raise ValueError("give asset_id or fleet, not both")
        return self


class AlertRuleChange(StrictModel):
    """A rule's new condition, hysteresis and/or whether it is enabled (its scope does not change)."""

    condition: Condition | None = None
    hysteresis: float | None = Field(default=None, ge=0, le=0.5, allow_inf_nan=False)
    enabled: bool | None = Field(default=None, description="false: the rule decides nothing, and the alerts it "
                                                           "holds open are cleared; true: it decides again from "
                                                           "each component's next measurement on.")


class AlertRulePublic(BaseModel):
    id: str
    asset_id: str | None
    component: str | None
    fleet: str | None
    condition: dict[str, Any]
    hysteresis: float
    created_at: datetime
    enabled: bool = Field(description="A disabled rule is kept but decides nothing (PATCH enabled).")


class AlertRulesPublic(BaseModel):
    items: list[AlertRulePublic]
    total: int


class Acknowledgement(BaseModel):
    """Who acknowledged an open alert, when, and what they noted."""

    at: datetime
    by: str = Field(description="The key that acknowledged it, by its fingerprint (key-…), or \"open\".")
    note: str | None = None


class AlertEventPublic(BaseModel):
    """One raised or cleared alert."""

    id: str = Field(description="Unique; a webhook receiver de-duplicates by it.")
    position: int = Field(description="The event's place in the feed: `after=` this reads the events after it.")
    type: Literal["raised", "cleared"]
    rule: str = Field(description="The rule's id.")
    asset: str
    component: str
    seq: int = Field(description="The asset's measurement that decided it (0 for a rule deleted).")
    cycles: float
    values: dict[str, Any] = Field(description="The values that decided it: the value, the level, the condition.")
    time: datetime
    superseded_at: datetime | None = Field(
        default=None, description="Set when a replay, retraction or correction no longer derives this event.")
    acknowledged: Acknowledgement | None = Field(
        default=None, description="A raised event an operator acknowledged (POST /v1/alerts/{event_id}/ack).")


class AlertEventsPublic(BaseModel):
    items: list[AlertEventPublic]
    next: str = Field(description="Where to read on: pass as `after=` for the next page, or to poll for "
                                  "new events. Given on every page, the last and an empty one too.")
    more: bool = Field(description="Whether events after this page are there now (read on at once), "
                                   "or this page reached the end (poll `next` later).")


class OpenAlert(BaseModel):
    rule: str
    asset: str
    component: str
    since: AlertEventPublic = Field(description="The event that raised it (its `id` acknowledges it).")


class OpenAlertsPublic(BaseModel):
    items: list[OpenAlert]
    total: int


class AcknowledgementIn(StrictModel):
    """Body of ``POST /v1/alerts/{event_id}/ack`` (optional)."""

    note: str | None = Field(default=None, max_length=500, description="What the operator noted.")


def _every_event_type() -> list[Literal["raised", "cleared"]]:
    return ["raised", "cleared"]


#: The longest webhook URL (the column holds 2,000 characters).
WEBHOOK_URL_MAX_LENGTH = 2000
_URL_CHARACTERS = re.compile(r"[A-Za-z0-9\-._~:/?#\[\]@!$&'()*+,;=%]*")  # RFC 3986, nothing else
_BAD_PERCENT = re.compile(r"%(?![0-9A-Fa-f]{2})")
_HOST_LABEL = re.compile(r"(?!-)[a-z0-9-]{1,63}(?<!-)")


def webhook_url_problem(url: str) -> str | None:
    """What makes ``url`` unfit to be a webhook's target, or None when it is fit.

    Strict on purpose, and nothing is ever stripped or rewritten: the URL must be
    ``http://`` or ``https://`` with a host name or address, in printable ASCII without
    whitespace or control characters, made of the characters RFC 3986 allows (with
    well-formed percent escapes), without credentials (userinfo) or a fragment, with a
    port (if any) of 1–65535, and at most ``WEBHOOK_URL_MAX_LENGTH`` characters long.
    """
    if len(url) > WEBHOOK_URL_MAX_LENGTH:
        return f"the URL is longer than {WEBHOOK_URL_MAX_LENGTH:,} characters"
    if "\r" in url or "\n" in url:
        return "the URL must not contain a carriage return or a line feed"
    if any(c.isspace() for c in url):
        return "the URL must not contain whitespace"
    if any(ord(c) < 0x20 or ord(c) == 0x7F for c in url):
        return "the URL must not contain control characters"
    if not url.isascii():
        return "the URL must be ASCII: give the host in punycode and percent-encode the path"
    if not _URL_CHARACTERS.fullmatch(url):
        bad = next(c for c in url if not _URL_CHARACTERS.fullmatch(c))
        return f"the URL must not contain {bad!r} (percent-encode it)"
    if _BAD_PERCENT.search(url):
        return "the URL has a '%' that is not followed by two hexadecimal digits"
    if "#" in url:
        return "the URL must not have a fragment ('#…')"
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError as exc:
        return f"the URL cannot be parsed: {exc}"
    if parts.scheme not in ("http", "https") or not url[len(parts.scheme):].startswith("://"):
        return "the URL must be http:// or https://"
    if "@" in parts.netloc:
        return "the URL must not carry credentials (user@ or user:password@)"
    host = parts.hostname
    if not host:
        return "the URL must have a host"
    if port == 0:
        return "the URL's port must be 1–65535"
    if parts.netloc.startswith("["):
        try:
            ipaddress.IPv6Address(host)
        except ValueError:
            return f"the URL's host [{host}] is not an IPv6 address"
        if "%" in host:
            return "the URL's IPv6 host must not name a zone ('%…')"
    elif len(host) > 253 or not all(_HOST_LABEL.fullmatch(label) for label in host.split(".")):
        return f"the URL's host {host!r} is not a host name or an IPv4 address"
    return None


class WebhookIn(StrictModel):
    url: str = Field(min_length=1, max_length=WEBHOOK_URL_MAX_LENGTH,
                     description="http(s) URL on a host of WEBHOOK_ALLOWED_HOSTS; printable ASCII without "
                                 "whitespace, control characters, credentials or a fragment (nothing is "
                                 "stripped: such a URL is refused).")
    secret: str = Field(min_length=16, max_length=200, description="The HMAC-SHA256 key of the signatures.")
    events: list[Literal["raised", "cleared"]] = Field(default_factory=_every_event_type,
                                                       min_length=1, max_length=2)

    @field_validator("url")
    @classmethod
    def _strict_url(cls, url: str) -> str:
        problem = webhook_url_problem(url)
        if problem is not None:
            raise ValueError(problem)
        return url


class WebhookPublic(BaseModel):
    id: str
    url: str
    events: list[str]
    created_at: datetime


class WebhooksPublic(BaseModel):
    items: list[WebhookPublic]
    total: int


class WebhookDeliveryPublic(BaseModel):
    id: int
    event_id: str
    status: Literal["pending", "delivered", "failed"]
    attempts: int
    created_at: datetime
    next_attempt_at: datetime | None
    last_attempt_at: datetime | None
    last_status: int | None = Field(description="The receiver's last HTTP status, if it answered.")
    last_error: str | None
    delivered_at: datetime | None


class WebhookDeliveriesPublic(BaseModel):
    items: list[WebhookDeliveryPublic]
    total: int


class WebhookPayload(BaseModel):
    """The JSON body of a webhook POST. Headers: ``X-Resonance-Event-Id`` (the event's id),
    ``X-Resonance-Signature: t=<unix time>,v1=<hex HMAC-SHA256 of "<t>.<body>" with the secret>``."""

    id: str
    type: Literal["raised", "cleared"]
    webhook: str
    event: AlertEventPublic
