"""One suffix for seconds: the webhook settings are ``_S`` like the others, and their ``_SECONDS`` names of
the release before are still read (docs/alerts.md, "Webhooks")."""

from __future__ import annotations

import argparse

import pytest

from app import cli, serve
from app.config import Settings

RENAMED = {"WEBHOOK_TIMEOUT": "webhook_timeout_s", "WEBHOOK_RETRY_BASE": "webhook_retry_base_s",
           "WEBHOOK_RETRY_MAX_DELAY": "webhook_retry_max_delay_s", "WEBHOOK_RETRY_FOR": "webhook_retry_for_s"}


@pytest.mark.parametrize("env", sorted(RENAMED))
def test_a_webhook_setting_is_read_by_its_new_name_and_by_its_old_one(monkeypatch, env):
    field = RENAMED[env]
    monkeypatch.setenv(f"{env}_SECONDS", "3.5")
    assert getattr(Settings(), field) == 3.5  # the old name, for one release
    monkeypatch.setenv(f"{env}_S", "4.5")
    assert getattr(Settings(), field) == 4.5  # the new name wins when both are set


def test_every_setting_in_seconds_ends_in_s():
    assert not [name for name in Settings.model_fields if name.endswith("_seconds")]


def test_a_bad_value_under_the_old_name_is_refused(monkeypatch):
    monkeypatch.setenv("WEBHOOK_TIMEOUT_SECONDS", "61")  # at most 60
    with pytest.raises(ValueError, match="webhook_timeout"):
        Settings()


def _options(parser: argparse.ArgumentParser) -> list[str]:
    """Every option string of ``parser`` and of its sub-commands, however deep."""
    found = []
    for action in parser._actions:
        found += action.option_strings
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                found += _options(sub)
    return found


def test_no_command_line_option_spells_out_seconds():
    options = _options(cli.build_parser()) + _options(serve.build_parser())
    assert "--timeout-graceful-shutdown" in options and "--interval" in options  # the walk reaches sub-commands
    assert not [o for o in options if o.endswith(("-seconds", "-secs"))]
