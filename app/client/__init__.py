"""A typed Python client of the Resonance service (docs/client.md).

``ResonanceClient`` (sync) and ``AsyncResonanceClient`` (async) have one method per
operation of the HTTP API, named after its ``operationId`` in snake case
(``createAsset`` → ``create_asset``), and return the API's own pydantic models
(:mod:`app.schemas`). Errors are :class:`ResonanceError` (the service's RFC 9457
problem document) and :class:`ResonanceConnectionError` (the service out of reach).
Retries follow :class:`RetryPolicy`: reads, replays, and measurement posts whose
measurements all carry a client ``id``.
"""

from app.client._core import DEFAULT_URL, KEY_ENV, NO_RETRIES, URL_ENV, RetryPolicy
from app.client.aio import AsyncMeasurementSocket, AsyncResonanceClient
from app.client.errors import (
    ResonanceClientError,
    ResonanceConnectionError,
    ResonanceError,
    WebSocketUnavailable,
)
from app.client.sync import MeasurementSocket, ResonanceClient

__all__ = [
    "DEFAULT_URL", "KEY_ENV", "NO_RETRIES", "URL_ENV", "AsyncMeasurementSocket", "AsyncResonanceClient",
    "MeasurementSocket", "ResonanceClient", "ResonanceClientError", "ResonanceConnectionError",
    "ResonanceError", "RetryPolicy", "WebSocketUnavailable",
]
