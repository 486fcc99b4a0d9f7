"""``resonance events follow``: tail the feed of raised and cleared alerts (GET /v1/events), resumably.

The reading position is a :class:`~app.client.FeedCursor`; how a page moves it is
:func:`app.client.feed.advance`. ``--cursor-file`` keeps it between runs, so a follower that
is stopped and started again prints each event once.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from app.cli.alerts import describe_values
from app.cli.common import EXIT_INTERRUPTED, EXIT_OK, Commands, Out, UsageError, num, when
from app.client import FeedCursor, ResonanceClient, ResonanceConnectionError, ResonanceError

#: the longest wait between polls while the service cannot be reached
MAX_OUTAGE_WAIT_S = 30.0


def register(cmd: Commands) -> None:
    events = cmd.group("events", "the feed of raised and cleared alerts")
    f = cmd.add("follow", "print the feed's events, oldest first, and wait for new ones (Ctrl-C stops)", follow,
                events)
    f.add_argument("--since", metavar="CURSOR",
                   help="start after this cursor (as printed when a follower stops), or 'now' for new events "
                        "only; default: the cursor file's, else the feed's start")
    f.add_argument("--cursor-file", type=Path, metavar="FILE",
                   help="read the starting cursor from FILE and keep it there after every page (resumable)")
    f.add_argument("--asset", help="only this asset's events")
    f.add_argument("--type", choices=["raised", "cleared"], help="only this type")
    f.add_argument("--interval", type=float, default=2.0, metavar="SECONDS",
                   help="wait between polls once the feed is read to its end (default 2)")
    f.add_argument("--limit", type=int, default=100, help="events per request (default 100)")
    f.add_argument("--once", action="store_true", help="print what the feed holds now and stop")


def load_cursor(path: Path | None) -> FeedCursor | None:
    if path is None:
        return None
    try:
        return FeedCursor.from_json(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror}") from None
    except ValueError as exc:
        raise UsageError(f"{path}: {exc}") from None


def save_cursor(path: Path | None, cursor: FeedCursor) -> None:
    if path is None:
        return
    try:
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(cursor.to_json() + "\n", encoding="utf-8")
        tmp.replace(path)
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror}") from None


def event_line(e: Any) -> str:
    return (f"{when(e.time)}  {e.type:<7}  {e.asset} / {e.component}  rule {e.rule}  seq {e.seq}  "
            f"cycles {num(e.cycles)}  {describe_values(e.values)}"
            + (f"  (superseded {when(e.superseded_at)})" if e.superseded_at else ""))


def follow(args: argparse.Namespace, client: ResonanceClient, o: Out) -> int:
    if args.interval < 0 or args.limit < 1:
        raise UsageError("--interval must be at least 0 and --limit at least 1")
    cursor = load_cursor(args.cursor_file) or FeedCursor()
    if args.since == "now":
        cursor = skip_to_end(client, args)
    elif args.since is not None:
        cursor = FeedCursor(args.since)
    polled_once = False
    outage_wait = args.interval
    try:
        while True:
            try:
                moved_to, events = client.poll_events(cursor, args.asset, args.type, args.limit)
            except (ResonanceConnectionError, ResonanceError) as exc:
                unavailable = isinstance(exc, ResonanceConnectionError) or exc.status >= 500
                if args.once or not polled_once or not unavailable:
                    raise
                outage_wait = min(MAX_OUTAGE_WAIT_S, max(1.0, outage_wait * 2))
                o.note(f"resonance: {exc}; polling again in {outage_wait:.0f} s")
                time.sleep(outage_wait)
                continue
            polled_once, outage_wait = True, args.interval
            for e in events:
                if o.as_json:
                    o.json_line(e)
                else:
                    o.line(event_line(e), flush=True)
            moved = moved_to.after != cursor.after
            cursor = moved_to
            save_cursor(args.cursor_file, cursor)
            if not moved:
                if args.once:
                    return EXIT_OK
                time.sleep(args.interval)
    except KeyboardInterrupt:
        if cursor.after is not None:
            o.note(f"stopped; resume with --since {cursor.after}"
                   + ("" if args.cursor_file else " (or keep the cursor with --cursor-file)"))
        return EXIT_INTERRUPTED


def skip_to_end(client: ResonanceClient, args: argparse.Namespace) -> FeedCursor:
    """The cursor past every event the feed holds now (nothing of it is printed)."""
    cursor = FeedCursor()
    while True:
        moved_to, _ = client.poll_events(cursor, args.asset, args.type, args.limit)
        if moved_to.after == cursor.after:
            return moved_to
        cursor = moved_to
