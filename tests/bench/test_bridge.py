"""The Bridge section (bench/bridge.py) end to end at a few readings: mosquitto, the service and the
bridge as processes, its two tables filled for 1 and 8 devices. No timing is asserted (the figures
come from ``python -m bench --only bridge``); skipped without the mosquitto binary."""

from __future__ import annotations

import pytest

from bench import bridge


@pytest.mark.slow  # starts the service, a broker and the bridge as real processes
@pytest.mark.skipif(bridge.mosquitto_binary() is None, reason=bridge.NO_MOSQUITTO)
def test_a_short_run_fills_both_tables_for_one_and_eight_devices():
    sec = bridge.run(True, per_device={1: 6, 8: 4})
    assert sec.title == "Bridge"
    tables = [block for block in sec.body.split("\n\n") if block.startswith("| devices |")]
    assert len(tables) == 2
    for block in tables:
        rows = block.splitlines()[2:]
        assert [r.split(" | ")[0] for r in rows] == ["| 1 device", "| 8 devices"]
        assert all("–" not in r for r in rows), rows  # every figure measured (no NaN, no missing latency)
    assert [line.split(":")[0] for line in sec.summary] == ["bridge 1 device(s)", "bridge 8 device(s)"]


def test_without_mosquitto_the_section_says_why(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(bridge, "mosquitto_binary", lambda: None)
    sec = bridge.run(True)
    assert "no mosquitto binary" in sec.body and sec.summary == [f"bridge: {bridge.NO_MOSQUITTO}"]


def test_too_few_readings_are_refused():
    if bridge.mosquitto_binary() is None:
        pytest.skip(bridge.NO_MOSQUITTO)
    with pytest.raises(ValueError, match="more than 3 readings"):
        bridge.run(True, per_device={1: 3})
