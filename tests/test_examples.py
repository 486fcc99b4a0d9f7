"""The scripts in ``examples/`` run end to end against a real service process."""

from __future__ import annotations

import importlib.util
import sys

import pytest

from app.client import ResonanceClient
from tests.factories import REPO
from tests.processes import Served


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"examples.{name}", REPO / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[f"examples.{name}"] = module  # a dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow  # starts the service as a real process
def test_a_fleet_fitted_over_http_gives_new_assets_a_better_early_life_rul(tmp_path):
    """examples/fleet_virkler.py on 24 Virkler panels: 12 members, 12 new assets created twice."""
    from bench import datasets

    try:
        panels = datasets.virkler()[:24]
    except FileNotFoundError as exc:
        pytest.skip(str(exc))
    example = _load("fleet_virkler")
    srv = Served(tmp_path, workers=1)
    try:
        srv.wait_started(1)
        with ResonanceClient(srv.url, timeout=300.0) as client:
            outcomes = example.run(client, panels, stage=0.25, every=4, fleet="virkler")
            members = client.read_fleet_prior("virkler")
    finally:
        srv.stop()
    assert members.n_components == 12
    s = example.summary(outcomes)
    fleet, independent = s["from_fleet"], s["independent"]
    assert fleet["n"] == independent["n"] == 12
    # the fleet prior is both more accurate and sharper early in life, and still covers
    assert fleet["median_error"] < 0.6 * independent["median_error"], s
    assert fleet["median_width"] < 0.6 * independent["median_width"], s
    assert fleet["coverage_90"] >= 0.75, s


def test_without_its_data_the_fleet_example_says_where_they_come_from(tmp_path, capsys):
    """No traceback: exit 2, the missing file and the data's public sources on stderr."""
    example = _load("fleet_virkler")
    missing = tmp_path / "virkler.csv"
    assert example.main(["--data", str(missing), "--url", "http://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert str(missing) in err and "specimen,cycles,crack_length_mm" in err and "hierRegSDE" in err


def test_the_electric_oil_pump_example_is_a_system_and_a_revision_of_the_steam_turbine(client):
    """examples/steam_turbine_electric_oil_pump.json (README, step 8): the steam turbine whose main oil
    pump is motor-driven. POST /v1/systems takes it; as a revision of the turbine, f9 is edited (its
    "shaft speed" precondition gone) and the f5 -> f9 coupling is removed, nothing else."""
    import json

    electric = json.loads((REPO / "examples" / "steam_turbine_electric_oil_pump.json").read_text())
    turbine = json.loads((REPO / "examples" / "steam_turbine.json").read_text())
    created = client.post("/v1/systems", json=electric)
    assert created.status_code == 201, created.text
    assert created.json()["units"] == len(turbine["units"])
    assert "precondition" not in next(u for u in electric["units"] if u["id"] == "f9")
    assert [(c["source"], c["target"]) for c in electric["couplings"]] == [("f4", "f11")]

    sid = client.post("/v1/systems", json=turbine).json()["id"]
    revised = client.put(f"/v1/systems/{sid}", json=electric)
    assert revised.status_code == 200, revised.text
    changes = revised.json()["changes"]
    assert revised.json()["revision"] == 2
    assert changes["units"] == {"added": [], "removed": [], "edited": ["f9"],
                                "edited_fields": {"f9": ["description", "precondition"]}}
    assert [(e["source"], e["target"], e["labels"]) for e in changes["couplings"]["removed"]] == [
        ("f5", "f9", ["shaft speed"])]
    assert changes["couplings"]["added"] == [] and changes["system_fields"] == ["couplings"]
