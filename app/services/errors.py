"""Errors raised by services and turned into RFC 9457 problems by the web layer."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


class ServiceError(Exception):
    """Base class: an HTTP status, a short title and a human-readable detail."""

    status = 500
    title = "Internal Server Error"
    type = "about:blank"

    def __init__(self, detail: str, *, errors: list[dict[str, Any]] | None = None,
                 extra: dict[str, Any] | None = None, headers: dict[str, str] | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.errors = errors
        self.extra = extra or {}
        #: HTTP headers of the answer (e.g. ``Retry-After`` of a 503)
        self.headers = headers or {}
        #: the index of the item of a batch that failed, when one did; the field locations in
        #: ``errors`` are then relative to that item
        self.item: int | None = None

    def of_item(self, i: int | None) -> ServiceError:
        """This error marked as the failure of item ``i`` of a batch (see :meth:`located`)."""
        self.item = i
        return self

    def located(self, where: Sequence[str | int], *, indexed: bool = True) -> ServiceError:
        """This error with its field locations placed in the request, for the web layer to say.

        Every ``loc`` goes under ``where`` and, when ``indexed`` and an item failed, that
        item's index: a batch's item 3 becomes ``[*where, 3, *loc]``.
        """
        prefix = [*where, self.item] if indexed and self.item is not None else list(where)
        if self.errors:
            self.errors = [{**e, "loc": [*prefix, *e["loc"]]} for e in self.errors]
        return self


class NotFound(ServiceError):
    status = 404
    title = "Not Found"


def asset_not_found(asset_id: str) -> NotFound:
    """The 404 for an asset that does not exist or belongs to another tenant."""
    return NotFound(f"asset {asset_id!r} does not exist")


class Conflict(ServiceError):
    status = 409
    title = "Conflict"
    type = "urn:resonance:problem:conflict"


class Invalid(ServiceError):
    """A request that is well-formed JSON but violates a domain rule (422)."""

    status = 422
    title = "Unprocessable Content"
    type = "urn:resonance:problem:validation-error"

    @classmethod
    def at(cls, loc: list[str | int], msg: str) -> Invalid:
        """A single-field validation error at ``loc`` (in the request, or in the failing item of a batch)."""
        return cls(msg, errors=[{"loc": loc, "msg": msg}])


class PayloadTooLarge(ServiceError):
    status = 413
    title = "Content Too Large"


class UnsupportedMediaType(ServiceError):
    status = 415
    title = "Unsupported Media Type"
