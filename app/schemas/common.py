"""Pagination shared by the list endpoints."""

from __future__ import annotations

from typing import Annotated

from fastapi import Query

MAX_PAGE = 1000

Limit = Annotated[int, Query(ge=1, le=MAX_PAGE, description="Page size.")]
Offset = Annotated[int, Query(ge=0, le=2**62, description="Items to skip.")]

#: ``?revision=n`` of the system reads (SPEC §8.1): that revision instead of the current one.
RevisionQuery = Annotated[int | None, Query(ge=1, le=2**31 - 1, description=(
    "Read this revision of the system (SPEC §8.1); the current one when absent. 404 when the "
    "system has no revision of that number."))]
