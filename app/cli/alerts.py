"""``resonance alerts list|ack``: the alerts open now, and acknowledging them.

An acknowledgement is kept by the service, on the event that raised the alert
(``POST /v1/alerts/{event_id}/ack``, docs/alerts.md), so every operator and the dashboard see
it. The first one stands; an alert that clears and is raised again is a new alert, with a new
id, to acknowledge afresh.
"""

from __future__ import annotations

import argparse
from typing import Any

from app.cli.common import EXIT_OK, EXIT_REFUSED, Commands, Out, UsageError, num, when
from app.client import ResonanceClient


def register(cmd: Commands) -> None:
    alerts = cmd.group("alerts", "the alerts open now, and acknowledging them")
    ls = cmd.add("list", "the alerts open now (rules raised and not cleared), oldest first", alert_list, alerts)
    ls.add_argument("--asset", help="only this asset's alerts")
    ls.add_argument("--unacked", action="store_true", help="only the alerts not acknowledged yet")
    ack = cmd.add("ack", "acknowledge open alerts (kept by the service, shown to every operator)", alert_ack,
                  alerts)
    ack.add_argument("alert_ids", nargs="*", metavar="ALERT",
                     help="the alert's id as alerts list shows it (a unique prefix is enough)")
    ack.add_argument("--all", action="store_true", help="every open alert not acknowledged yet (of --asset, if given)")
    ack.add_argument("--asset", help="with --all: only this asset's alerts")
    ack.add_argument("--note", default=None, help="a note kept with the acknowledgement (at most 500 characters)")


def describe_values(values: dict[str, Any]) -> str:
    """An event's deciding values, e.g. ``failure_probability 0.12 (at_least 0.1, horizon_cycles 5,000)``."""
    items = [(k, v) for k, v in values.items() if k != "hysteresis"]
    if not items:
        return ""
    show = [f"{k} {num(v, 3) if isinstance(v, (int, float)) and not isinstance(v, bool) else v}" for k, v in items]
    return show[0] + (f" ({', '.join(show[1:])})" if len(show) > 1 else "")


def _acknowledged(alert: Any) -> str:
    ack = alert.since.acknowledged
    return "" if ack is None else f"{ack.by} {when(ack.at)}"


def alert_list(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    alerts = client.list_open_alerts(args.asset).items
    if args.unacked:
        alerts = [a for a in alerts if a.since.acknowledged is None]
    if o.as_json:
        o.json([a.model_dump(mode="json", by_alias=True) for a in alerts])
        return EXIT_OK
    o.table(f"open alerts ({len(alerts)})",
            ["alert", "asset", "component", "rule", "since", "cycles", "values", "acknowledged"],
            [(a.since.id, a.asset, a.component, a.rule, when(a.since.time), num(a.since.cycles),
              describe_values(a.since.values), _acknowledged(a)) for a in alerts])
    return EXIT_OK


def alert_ack(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    if args.all == bool(args.alert_ids):
        raise UsageError("name the alerts to acknowledge, or give --all")
    if args.asset and not args.all:
        raise UsageError("--asset goes with --all")
    if args.note is not None and len(args.note) > 500:
        raise UsageError("--note takes at most 500 characters")
    open_alerts = {a.since.id: a for a in client.list_open_alerts(args.asset if args.all else None).items}
    if args.all:
        chosen = [i for i, a in open_alerts.items() if a.since.acknowledged is None]
    else:
        chosen = []
        for given in args.alert_ids:
            matches = [i for i in open_alerts if i.startswith(given)]
            if len(matches) != 1:
                o.note(f"resonance: {'no open alert' if not matches else 'more than one open alert'} "
                       f"has an id starting {given!r} (alerts list shows them); nothing was acknowledged")
                return EXIT_REFUSED
            chosen.append(matches[0])
    done = [client.acknowledge_alert(alert_id, args.note) for alert_id in chosen]
    if o.as_json:
        o.json([a.model_dump(mode="json", by_alias=True) for a in done])
    else:
        for a in done:
            note = a.since.acknowledged.note if a.since.acknowledged else None
            o.line(f"acknowledged {a.since.id} ({a.asset} / {a.component}, rule {a.rule}) by {_acknowledged(a)}"
                   + (f": {note}" if note else ""))
    return EXIT_OK
