"""Errors raised by the FRAM domain.

A :class:`DefinitionError` carries a list of field-level problems so the web
layer can turn it into an RFC 9457 problem document (SPEC §5) without parsing
messages. Locations are relative to the definition body (no ``"body"`` prefix;
the web layer adds it).
"""

from __future__ import annotations

from typing import Any


class DefinitionError(ValueError):
    """A system definition that is well-formed but inconsistent at network level (SPEC §2.1).

    ``errors`` is a list of ``{"loc": [...], "msg": "..."}`` dicts, e.g.
    ``{"loc": ["couplings", 3], "msg": "coupling 3 removes f1 -> f2, which does not exist"}``.
    """

    def __init__(self, errors: list[dict[str, Any]]) -> None:
        if not errors:
            raise ValueError("DefinitionError needs at least one error")
        self.errors: list[dict[str, Any]] = [
            {"loc": list(e["loc"]), "msg": str(e["msg"])} for e in errors
        ]
        super().__init__("; ".join(e["msg"] for e in self.errors))


class NetworkTooLarge(DefinitionError):
    """A definition whose network would pass a size limit; ``limit`` says which one (``"couplings"``,
    ``"shared_labels"``), so the caller can name the setting behind it. Raised before the network is built."""

    def __init__(self, loc: list[Any], msg: str, limit: str) -> None:
        super().__init__([{"loc": loc, "msg": msg}])
        self.limit = limit
