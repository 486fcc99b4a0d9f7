"""``resonance serve`` and ``resonance openapi``: the two commands that may load the service itself."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from app.cli.common import EXIT_OK, Commands, Out, write_output
from app.client import ResonanceClient


def register(cmd: Commands) -> None:
    serve = cmd.sub.add_parser("serve", help="migrate the database and serve the API",
                               description="Migrate the database (DATABASE_URL) to head and serve the API.")
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    serve.add_argument("--log-level", default="info",
                       choices=["critical", "error", "warning", "info", "debug", "trace"])
    serve.add_argument("--no-migrate", action="store_true", help="do not run the migrations first")
    serve.set_defaults(handler=None, local_command=run_serve)
    oa = cmd.add("openapi", "print the service's OpenAPI document", openapi)
    oa.add_argument("--local", action="store_true", help="this installation's document, without a service")
    oa.add_argument("-o", "--output", type=Path, metavar="FILE")


def run_serve(args: argparse.Namespace) -> int:
    # the server is imported here only: every other command needs the client alone
    from app import serve

    if not args.no_migrate:
        from app.config import get_settings
        from app.db.migrations import upgrade_to_head
        upgrade_to_head(get_settings().database_url)
    argv = ["--host", args.host, "--port", str(args.port), "--workers", str(args.workers),
            "--log-level", args.log_level]
    return serve.main(argv)


def local_openapi() -> str:
    from app.openapi_export import render

    return render()


def openapi(args: argparse.Namespace, client: ResonanceClient | None, o: Out) -> int:
    if args.local or client is None:
        text = local_openapi()
    else:
        text = json.dumps(client.openapi(), indent=2) + "\n"
    write_output(o, text, args.output)
    if args.output is not None:
        o.note(f"wrote {args.output}")
    return EXIT_OK
