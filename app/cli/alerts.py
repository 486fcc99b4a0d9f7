"""``resonance alerts list|ack``: the alerts open now, and the operator's acknowledgements of them.

The service keeps no acknowledgement (docs/alerts.md): ``alerts ack`` records one in a file on
this machine (``--ack-file``, default ``$RESONANCE_ACK_FILE`` or
``$XDG_STATE_HOME/resonance/acknowledged.json``), keyed by the id of the event that raised
the alert. An alert that clears and is raised again has a new id, so it is shown afresh.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from app.cli.common import EXIT_OK, EXIT_REFUSED, Commands, Out, UsageError, num, when
from app.client import ResonanceClient

ACK_FILE_ENV = "RESONANCE_ACK_FILE"


def default_ack_file() -> Path:
    if os.environ.get(ACK_FILE_ENV):
        return Path(os.environ[ACK_FILE_ENV])
    state = os.environ.get("XDG_STATE_HOME") or os.path.join(os.path.expanduser("~"), ".local", "state")
    return Path(state) / "resonance" / "acknowledged.json"


def register(cmd: Commands) -> None:
    alerts = cmd.group("alerts", "the alerts open now, and acknowledging them")
    ls = cmd.add("list", "the alerts open now (rules raised and not cleared), oldest first", alert_list, alerts)
    ls.add_argument("--asset", help="only this asset's alerts")
    ls.add_argument("--unacked", action="store_true", help="only the alerts not acknowledged yet")
    ls.add_argument("--ack-file", type=Path, default=None, metavar="FILE",
                    help=f"where acknowledgements are kept (default ${ACK_FILE_ENV}, else "
                         "$XDG_STATE_HOME/resonance/acknowledged.json)")
    ack = cmd.add("ack", "acknowledge open alerts (recorded on this machine; the service keeps none)", alert_ack,
                  alerts)
    ack.add_argument("alert_ids", nargs="*", metavar="ALERT",
                     help="the alert's id as alerts list shows it (a unique prefix is enough)")
    ack.add_argument("--all", action="store_true", help="every open alert (of --asset, if given)")
    ack.add_argument("--asset", help="with --all: only this asset's alerts")
    ack.add_argument("--note", default="", help="a note kept with the acknowledgement")
    ack.add_argument("--ack-file", type=Path, default=None, metavar="FILE", help="as for alerts list")


def read_acks(path: Path) -> dict[str, dict[str, Any]]:
    """The acknowledgements kept in ``path`` ({} when there is no file yet)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror}") from None
    except ValueError:
        raise UsageError(f"{path} is not an acknowledgement file (JSON); move it away or pass --ack-file") from None
    if not isinstance(data, dict) or not all(isinstance(v, dict) for v in data.values()):
        raise UsageError(f"{path} is not an acknowledgement file; move it away or pass --ack-file")
    return data


def write_acks(path: Path, acks: dict[str, dict[str, Any]]) -> None:
    """Replace the file at once (a crash leaves the old one or the new one, never half of one)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".acknowledged-", suffix=".json")
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(acks, f, indent=2, sort_keys=True)
            f.write("\n")
        os.replace(tmp, path)
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror}") from None


def describe_values(values: dict[str, Any]) -> str:
    """An event's deciding values, e.g. ``failure_probability 0.12 (at_least 0.1, horizon_cycles 5,000)``."""
    items = [(k, v) for k, v in values.items() if k != "hysteresis"]
    if not items:
        return ""
    show = [f"{k} {num(v, 3) if isinstance(v, (int, float)) and not isinstance(v, bool) else v}" for k, v in items]
    return show[0] + (f" ({', '.join(show[1:])})" if len(show) > 1 else "")


def alert_list(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    path = args.ack_file or default_ack_file()
    acks = read_acks(path)
    alerts = client.list_open_alerts(args.asset)
    if args.unacked:
        alerts = [a for a in alerts if a.since.id not in acks]
    if o.as_json:
        o.json([{**a.model_dump(mode="json", by_alias=True), "acknowledged": acks.get(a.since.id)} for a in alerts])
        return EXIT_OK
    o.table(f"open alerts ({len(alerts)})",
            ["alert", "asset", "component", "rule", "since", "cycles", "values", "acknowledged"],
            [(a.since.id, a.asset, a.component, a.rule, when(a.since.time), num(a.since.cycles),
              describe_values(a.since.values), acks[a.since.id]["at"] if a.since.id in acks else "")
             for a in alerts])
    return EXIT_OK


def alert_ack(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    if args.all == bool(args.alert_ids):
        raise UsageError("name the alerts to acknowledge, or give --all")
    if args.asset and not args.all:
        raise UsageError("--asset goes with --all")
    path = args.ack_file or default_ack_file()
    acks = read_acks(path)
    open_alerts = {a.since.id: a for a in client.list_open_alerts(args.asset if args.all else None)}
    if args.all:
        chosen = list(open_alerts)
    else:
        chosen = []
        for given in args.alert_ids:
            matches = [i for i in open_alerts if i.startswith(given)]
            if len(matches) != 1:
                o.note(f"resonance: {'no open alert' if not matches else 'more than one open alert'} "
                       f"has an id starting {given!r} (alerts list shows them); nothing was acknowledged")
                return EXIT_REFUSED
            chosen.append(matches[0])
    at = datetime.now(timezone.utc).isoformat(timespec="seconds")
    # acknowledgements of alerts no longer open are dropped: they can never be shown again
    kept = {i: v for i, v in acks.items() if i in open_alerts}
    for alert_id in chosen:
        a = open_alerts[alert_id]
        kept[alert_id] = {"at": kept.get(alert_id, {}).get("at", at), "note": args.note, "rule": a.rule,
                          "asset": a.asset, "component": a.component, "service": client.base_url}
    write_acks(path, kept)
    if o.as_json:
        o.json({i: kept[i] for i in chosen})
    else:
        for alert_id in chosen:
            a = open_alerts[alert_id]
            o.line(f"acknowledged {alert_id} ({a.asset} / {a.component}, rule {a.rule})")
    return EXIT_OK
