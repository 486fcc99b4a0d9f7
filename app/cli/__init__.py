"""The ``resonance`` command line: serve the API, and drive a running service (docs/client.md).

Commands: ``serve``; ``bridge`` (the plant-data bridge, :mod:`app.bridge`); ``systems
import|list|show|coupling|export|revise|revisions``; ``assets create|list|show|delete``;
``components rebind``; ``renew``, ``renewals list|delete`` and ``life-records``; ``measurements
push|list|retract|correct``; ``loads push|list|delete``; ``fleets list|show|fit``; ``alerts
list|ack``; ``events follow``; ``webhooks add|list|deliveries|delete``; ``rul`` (``--duty`` for a
forecast); ``history``; ``replay``; ``openapi``; and the older ``import-xfmv`` / ``export-xfmv``.
Each resource's commands are in a module of this package; they drive the service through
:mod:`app.client` alone (only ``serve`` and ``openapi --local`` load the service itself;
``bridge`` runs a process of its own). ``--url`` and ``--key`` (before or after the command)
override ``RESONANCE_URL`` and ``RESONANCE_API_KEY``; ``--json`` prints the API's JSON instead of tables.

Exit status: 0 done; 2 usage (a bad option or URL, an unreadable or malformed file: nothing
was sent); 3 the service refused (a 4xx; its problem's title and detail on standard error);
4 the service could not be reached, or failed (a 5xx); 130 interrupted; 141 standard output
closed by its reader (``| head``).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from typing import TextIO

import httpx

from app.cli import (
    alerts,
    assets,
    bridge,
    components,
    events,
    fleets,
    history,
    loads,
    measurements,
    renewals,
    rul,
    service,
    systems,
    webhooks,
)
from app.cli.common import (
    EXIT_BROKEN_PIPE,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_REFUSED,
    EXIT_UNAVAILABLE,
    EXIT_USAGE,
    Commands,
    Out,
    UsageError,
    common_options,
)
from app.client import (
    KEY_ENV,
    URL_ENV,
    ResonanceClient,
    ResonanceConnectionError,
    ResonanceError,
    RetryNotice,
    RetryPolicy,
    UnexpectedAnswer,
)

__all__ = ["EXIT_OK", "EXIT_REFUSED", "EXIT_UNAVAILABLE", "EXIT_USAGE", "build_parser", "main"]

#: the resources' modules, in the order ``resonance --help`` lists them
MODULES = (service, bridge, systems, assets, components, renewals, measurements, loads, fleets, alerts, events,
           webhooks, rul, history)


def build_parser() -> argparse.ArgumentParser:
    common = common_options()
    parser = argparse.ArgumentParser(prog="resonance", parents=[common],
                                     description="Resonance prognostics service: serve it, or drive a running one.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    cmd = Commands(sub, common)
    for module in MODULES:
        module.register(cmd)
    return parser


class Notices:
    """The client's retry callback: a one-line notice on standard error before each retry, and
    no wait at all for a service that refused the first connection (unless ``--retries`` was given)."""

    def __init__(self, err: TextIO, wait_for_start: bool) -> None:
        self.err, self.wait_for_start = err, wait_for_start

    def __call__(self, notice: RetryNotice) -> bool | None:
        if notice.not_sent and not notice.answered and not self.wait_for_start:
            return False
        print(f"resonance: {notice.describe()}", file=self.err, flush=True)
        return None


def _hint_401(args: argparse.Namespace) -> str:
    if getattr(args, "key", None) or os.environ.get(KEY_ENV):
        source = "--key" if getattr(args, "key", None) else KEY_ENV
        return f"hint: the service did not accept the API key from {source}; check it"
    return f"hint: the service needs an API key: pass --key KEY or set {KEY_ENV}"


def _hint_unreachable(client: ResonanceClient) -> str:
    return (f"hint: is the service running at {client.base_url}? Set --url or {URL_ENV}; "
            "--retries N waits for a service that is starting")


def _quiet_broken_pipe(out: TextIO) -> int:
    """Standard output was closed by its reader: stop without a traceback. Python would try to
    flush it again on exit, so it is pointed at /dev/null first."""
    if out is sys.stdout:
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):  # no real file descriptor (a captured stream)
            pass
    return EXIT_BROKEN_PIPE


def main(argv: Sequence[str] | None = None, *, transport: httpx.BaseTransport | None = None,
         stdout: TextIO | None = None, stderr: TextIO | None = None) -> int:
    """Entry point of the ``resonance`` console script; returns the exit status.

    ``transport`` replaces the network (tests pass an ``httpx.MockTransport``).
    """
    out, err = stdout or sys.stdout, stderr or sys.stderr
    args = build_parser().parse_args(argv)
    if getattr(args, "local_command", None) is not None:
        return int(args.local_command(args))
    o = Out(out, err, bool(getattr(args, "json", False)))
    try:
        return _run(args, o, transport)
    except BrokenPipeError:
        return _quiet_broken_pipe(out)
    except KeyboardInterrupt:
        print("resonance: interrupted", file=err)
        return EXIT_INTERRUPTED


def _run(args: argparse.Namespace, o: Out, transport: httpx.BaseTransport | None) -> int:
    err = o.err
    if args.command == "openapi" and args.local:
        return service.openapi(args, None, o)
    explicit_retries = hasattr(args, "retries")
    retry = RetryPolicy(retries=max(0, args.retries)) if explicit_retries else None
    try:
        client = ResonanceClient(getattr(args, "url", None), getattr(args, "key", None), transport=transport,
                                 retry=retry, on_retry=Notices(err, wait_for_start=explicit_retries))
    except ValueError as exc:
        print(f"resonance: {exc}", file=err)
        return EXIT_USAGE
    with client:
        try:
            return int(args.handler(args, client, o))
        except UsageError as exc:
            print(f"resonance: {exc}", file=err)
            return EXIT_USAGE
        except ResonanceError as exc:
            print(exc.describe(), file=err)
            if exc.status == 401:
                print(_hint_401(args), file=err)
            return EXIT_REFUSED if exc.status < 500 else EXIT_UNAVAILABLE
        except ResonanceConnectionError as exc:
            print(str(exc), file=err)
            if not client.answered:
                print(_hint_unreachable(client), file=err)
            return EXIT_UNAVAILABLE
        except UnexpectedAnswer as exc:
            print(f"the service at {client.base_url} answered with an unexpected body: {exc}", file=err)
            return EXIT_UNAVAILABLE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
