"""Whether the server running this application has been asked to stop (docs/serving.md).

uvicorn's graceful shutdown waits for every open response to end, so a response that may
run for a long time (an events stream, an NDJSON measurement stream) asks this between
its steps and ends by itself.
"""

from __future__ import annotations

import signal


def server_stopping() -> bool:
    """True once the uvicorn server running this app has been asked to stop.

    The server is found, read-only, through the SIGTERM handler it installs (its bound
    ``handle_exit``); under any other server, or none, this is False.
    """
    server = getattr(signal.getsignal(signal.SIGTERM), "__self__", None)
    return bool(getattr(server, "should_exit", False))
