"""The names app.estimation.config held before the split keep working for one release, with a warning."""

from __future__ import annotations

import pytest

import app.estimation.config as config
from app.estimation import defaults, estimator_config


@pytest.mark.parametrize("name", sorted(config._MOVED))
def test_moved_name_is_the_new_one_and_warns(name: str) -> None:
    home = defaults if config._MOVED[name] == "app.estimation.defaults" else estimator_config
    with pytest.warns(DeprecationWarning, match=name):
        old = getattr(config, name)
    assert old is getattr(home, name)


def test_strict_model_is_strict_config() -> None:
    with pytest.warns(DeprecationWarning, match="StrictConfig"):
        assert config.StrictModel is config.StrictConfig  # type: ignore[attr-defined]


def test_an_unknown_name_is_still_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no_such_name"):
        config.no_such_name  # type: ignore[attr-defined]  # noqa: B018


def test_the_http_base_refuses_unknown_fields_like_the_engines() -> None:
    from pydantic import ValidationError

    from app.schemas.base import StrictModel

    class Body(StrictModel):
        a: int = 0

    class Engine(config.StrictConfig):
        a: int = 0

    for model in (Body, Engine):
        with pytest.raises(ValidationError, match="extra_forbidden|Extra inputs"):
            model.model_validate({"a": 1, "b": 2})
