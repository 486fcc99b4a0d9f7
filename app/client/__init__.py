"""A typed Python client of the Resonance service (docs/client.md).

``ResonanceClient`` (sync) and ``AsyncResonanceClient`` (async) have one method per
operation of the HTTP API, named after its ``operationId`` in snake case
(``createAsset`` → ``create_asset``), and return the models of :mod:`app.client.models`,
generated from ``openapi/openapi.json`` (imported with the first answer read, so that
importing the client stays cheap). A body is a dict, sent as it is, or such a model, of
which only the fields its caller set are sent. Errors are :class:`ResonanceError` (the
service's RFC 9457 problem document) and :class:`ResonanceConnectionError` (the service
out of reach). Retries follow :class:`RetryPolicy`: reads (forecasts too), replays, and
measurement and load-record posts whose items all carry a client ``id``.

The client imports nothing of the service (no ``app.schemas``, numpy or FastAPI): it can be
installed and used on its own.
"""

from app.client._core import (
    DEFAULT_URL,
    KEY_ENV,
    NO_RETRIES,
    URL_ENV,
    RetryNotice,
    RetryPolicy,
    normalise_url,
)
from app.client.aio import AsyncMeasurementSocket, AsyncResonanceClient
from app.client.errors import (
    ResonanceClientError,
    ResonanceConnectionError,
    ResonanceError,
    UnexpectedAnswer,
    WebSocketUnavailable,
)
from app.client.feed import FeedCursor
from app.client.sync import MeasurementSocket, ResonanceClient

__all__ = [
    "DEFAULT_URL", "KEY_ENV", "NO_RETRIES", "URL_ENV", "AsyncMeasurementSocket", "AsyncResonanceClient",
    "FeedCursor", "MeasurementSocket", "ResonanceClient", "ResonanceClientError", "ResonanceConnectionError",
    "ResonanceError", "RetryNotice", "RetryPolicy", "UnexpectedAnswer", "WebSocketUnavailable", "normalise_url",
]
