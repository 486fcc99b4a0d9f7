"""The base of the HTTP schemas: a body refuses unknown fields (SPEC §5).

A body's ``model`` and ``estimator`` objects are the engine's own configuration models, whose base is
:class:`app.estimation.config.StrictConfig`. The schemas cannot share that base without the web layer
deciding the engine's rules, nor can the engine import this one (it imports nothing of the web), so
there are two bases with the same rule: a misspelt key is an error at every level of a body.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class StrictModel(BaseModel):
    """An HTTP schema that refuses unknown fields: a misspelt key is an error, never silently ignored.

    Its numbers and booleans take the strict types of :mod:`app.estimation.bounds`: ``"700"`` is not
    a number and ``true`` is not 1, whether a body is read as JSON or as an already parsed object.
    """

    model_config = ConfigDict(extra="forbid")
