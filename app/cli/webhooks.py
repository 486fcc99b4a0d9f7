"""``resonance webhooks add|list|deliveries|delete`` (docs/alerts.md, "Webhooks")."""

from __future__ import annotations

import argparse
import secrets
from pathlib import Path

from app.cli.common import EXIT_OK, Commands, Out, UsageError, paging, when
from app.client import ResonanceClient

EVENT_TYPES = ("raised", "cleared")


def register(cmd: Commands) -> None:
    hooks = cmd.group("webhooks", "webhooks: signed, at-least-once delivery of alert events")
    add = cmd.add("add", "register a webhook (its host must be in the service's WEBHOOK_ALLOWED_HOSTS)",
                  webhook_add, hooks)
    # (dest "target": "url" is the service's --url)
    add.add_argument("target", metavar="URL", help="where the events are POSTed")
    add.add_argument("--secret-file", type=Path, metavar="FILE",
                     help="the HMAC-SHA256 key of the signatures (16 to 200 characters); without it one is "
                          "made and printed once, since the service never shows it again")
    add.add_argument("--events", default="raised,cleared", help="raised, cleared or both (default both)")
    paging(cmd.add("list", "list the webhooks (secrets are never shown)", webhook_list, hooks), limit=100)
    d = cmd.add("deliveries", "a webhook's delivery log: one row per event, its attempts and last answer",
                webhook_deliveries, hooks)
    d.add_argument("webhook_id", metavar="WEBHOOK")
    paging(d, limit=100)
    cmd.add("delete", "delete a webhook and its pending deliveries", webhook_delete, hooks).add_argument(
        "webhook_id", metavar="WEBHOOK")


def _secret(path: Path | None) -> tuple[str, bool]:
    """The secret and whether it was made here."""
    if path is None:
        return secrets.token_urlsafe(32), True
    try:
        return path.read_text(encoding="utf-8").strip(), False
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror}") from None


def webhook_add(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    events = [e.strip() for e in args.events.split(",") if e.strip()]
    if not events or any(e not in EVENT_TYPES for e in events):
        raise UsageError(f"--events is a comma-separated list of {', '.join(EVENT_TYPES)}")
    secret, made = _secret(args.secret_file)
    hook = client.create_webhook({"url": args.target, "secret": secret, "events": events})
    if o.as_json:
        o.json({**hook.model_dump(mode="json"), **({"secret": secret} if made else {})})
        return EXIT_OK
    o.line(f"webhook {hook.id}: {hook.url} for {', '.join(hook.events)}")
    if made:
        o.line(f"secret (shown once; the receiver checks X-Resonance-Signature with it): {secret}")
    return EXIT_OK


def webhook_list(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    page = client.list_webhooks(args.limit, args.offset)
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"webhooks ({len(page.items)} of {page.total})", ["id", "url", "events", "created"],
            [(h.id, h.url, ", ".join(h.events), when(h.created_at)) for h in page.items])
    return EXIT_OK


def webhook_deliveries(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    page = client.list_webhook_deliveries(args.webhook_id, args.limit, args.offset)
    if o.as_json:
        o.json(page)
        return EXIT_OK
    o.table(f"deliveries of {args.webhook_id} ({len(page.items)} of {page.total})",
            ["event", "status", "attempts", "last answer", "last error", "next attempt", "delivered"],
            [(d.event_id, d.status, d.attempts, d.last_status or "", d.last_error or "", when(d.next_attempt_at),
              when(d.delivered_at)) for d in page.items])
    return EXIT_OK


def webhook_delete(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    client.delete_webhook(args.webhook_id)
    if o.as_json:
        o.json({"deleted": args.webhook_id})
    else:
        o.line(f"deleted webhook {args.webhook_id}")
    return EXIT_OK
