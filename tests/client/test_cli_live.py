"""The ``resonance`` command line against a live service: every command, the exit codes, ``--json``,
and a 10,000-row push that is killed part-way and resumed."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from app.cli import main
from app.client import ResonanceClient
from app.client.models import AssetRul, AssetState, FleetFitPublic
from app.client.push import row_id
from tests.client.data import readings, write_csv
from tests.factories import ACK_A0, asset_body, plate_measurements, plate_model, steam_turbine
from tests.helpers import build_fleet, free_port
from tests.processes import REPO, LiveServer

MISSING = "00000000-0000-0000-0000-000000000000"


def run(live: LiveServer, *argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main([*argv, "--url", live.url], stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def _asset(client: ResonanceClient, name: str) -> str:
    return client.create_asset(asset_body(name, n_particles=200)).id


def test_systems_commands(live: LiveServer, tmp_path: Path) -> None:
    definition = tmp_path / "turbine.json"
    definition.write_text(json.dumps({**steam_turbine(), "name": "cli turbine"}))
    code, out, err = run(live, "systems", "import", str(definition), "--json")
    assert (code, err) == (0, "")
    sid = json.loads(out)["id"]
    code, out, _ = run(live, "systems", "list")
    assert code == 0 and sid in out and "cli turbine" in out
    code, out, _ = run(live, "systems", "show", sid)
    assert code == 0 and "coupling index" in out and "f4" in out
    code, out, _ = run(live, "systems", "coupling", sid)
    assert code == 0 and out.startswith("AHP weights")
    assert json.loads(run(live, "systems", "coupling", sid, "--json")[1])["units"]
    xfmv = tmp_path / "out.xfmv"
    code, out, _ = run(live, "systems", "export", sid, "-o", str(xfmv))
    assert code == 0 and xfmv.read_bytes().lstrip().startswith(b"<?xml") and "wrote" in out
    code, out, _ = run(live, "systems", "import", str(xfmv))
    assert code == 0 and out.startswith("created system ")
    code, out, _ = run(live, "import-xfmv", str(xfmv))  # the older spelling still works
    assert code == 0 and json.loads(out)["units"] == json.loads(run(live, "systems", "show", sid, "--json")[1])["units"]


def test_assets_commands_rul_replay_and_json(live: LiveServer, client: ResonanceClient, tmp_path: Path) -> None:
    body = tmp_path / "asset.json"
    body.write_text(json.dumps(asset_body("cli asset", n_particles=200, labels=["test-record", "bench:3"])))
    code, out, err = run(live, "assets", "create", str(body))
    assert (code, err) == (0, "")
    aid = out.strip()
    listed = next(line for line in run(live, "assets", "list", "--limit", "1000")[1].splitlines() if aid in line)
    assert "bench:3, test-record" in listed
    csv = write_csv(tmp_path / "r.csv", readings(40))
    code, out, err = run(live, "measurements", "push", aid, str(csv), "--no-progress")
    assert code == 0 and out.startswith("40 applied, 0 duplicates, 0 already stored; RUL median"), err
    code, out, _ = run(live, "assets", "show", aid)
    assert code == 0 and "cli asset" in out and "pf" in out and "ESS" in out and "labels bench:3, test-record" in out
    assert json.loads(run(live, "assets", "show", aid, "--json")[1])["id"] == aid
    code, out, err = run(live, "assets", "label", aid, "in-service", "bench:3")
    assert (code, err, out.strip()) == (0, "", f"cli asset  ({aid})  labels: bench:3, in-service")
    assert client.read_asset(aid).labels == ["bench:3", "in-service"]
    code, out, err = run(live, "assets", "label", aid, "twice", "twice")
    assert code != 0 and "duplicate label 'twice'" in err and client.read_asset(aid).labels == ["bench:3", "in-service"]
    code, out, _ = run(live, "assets", "label", aid, "--json")
    assert code == 0 and json.loads(out)["labels"] == []
    code, out, _ = run(live, "rul", aid)
    assert code == 0 and "RUL median" in out and "system" in out and "q0.95" in out
    code, out, _ = run(live, "rul", aid, "--json", "--quantiles", "0.1,0.9")
    assert code == 0
    assert AssetRul.model_validate_json(out) == client.read_asset_rul(aid, quantiles="0.1,0.9")
    code, out, _ = run(live, "rul", aid, "--horizon", "1000")
    assert code == 0 and "P(fail ≤ 1,000)" in out
    code, out, _ = run(live, "replay", aid, "--json")
    assert code == 0 and AssetState.model_validate_json(out) == client.read_asset_state(aid)
    assert "crack (m)" in run(live, "replay", aid)[1]
    code, out, _ = run(live, "measurements", "list", aid, "--limit", "5")
    assert code == 0 and "measurements (5 of 40)" in out
    code, out, _ = run(live, "assets", "delete", aid)
    assert (code, out.strip()) == (0, f"deleted asset {aid}")


def test_renewal_and_rebinding_commands(live: LiveServer, client: ResonanceClient) -> None:
    aid = _asset(client, "cli renewed")
    client.post_measurements(aid, plate_measurements(6))  # to 600 cycles
    renew = ["renew", aid, "c1", "--kind", "repair", "--cycles", "650", "--crack-mm", str(ACK_A0 * 1000),
             "--crack-sd-mm", "0.1", "--note", "weld repair"]
    code, out, err = run(live, *renew)
    assert (code, err) == (0, "")
    assert out.startswith("stored renewal ") and "of c1 at 650 cycles (repair): crack 10 mm (sd 0.1 mm)" in out
    assert out.splitlines()[1].startswith("c1 is in life 2 from 650 cycles")
    (record,) = client.list_renewals(aid, "c1").items
    assert record.crack_m is not None and (record.crack_m.mean, record.crack_m.sd) == (ACK_A0, 0.0001)
    code, out, _ = run(live, *renew)
    assert code == 0 and out.startswith("already stored, nothing changed: renewal ")
    code, _, err = run(live, "renew", aid, "c1", "--kind", "replace", "--cycles", "500", "--crack-mm", "10")
    assert code == 3 and "409" in err and "body.cycles" in err
    client.post_measurements(aid, [{**m, "cycles": m["cycles"] + 650.0} for m in plate_measurements(2)])
    code, out, _ = run(live, "measurements", "list", aid, "--life", "2")
    assert code == 0 and "measurements (2 of 2), life 2" in out
    code, out, _ = run(live, "history", aid, "--life", "1", "--last", "2")
    assert code == 0 and "history of " in out and "life 1 (rows 5–6 of 6)" in out
    code, out, _ = run(live, "renewals", "list", aid, "c1")
    assert code == 0 and "weld repair" in out and f"{record.record_id} " in out
    code, out, _ = run(live, "life-records", aid, "c1")
    assert code == 0 and "repair, crack 10 mm (sd 0.1 mm); weld repair" in out
    code, _, err = run(live, "renewals", "delete", aid, "c1", str(record.record_id))
    assert code == 3 and "reading" in err  # its life has readings

    sid = client.create_system(steam_turbine()).id
    bound = client.create_asset({"name": "cli rebound", "system_id": sid, "particle_budget": 1200, "seed": 1,
                                 "components": [{"id": cid, "unit_id": unit, "model": plate_model(),
                                                 "estimator": {"method": "coupling_aware"}}
                                                for cid, unit in (("rotor", "f4"), ("tank", "f11"))]}).id
    code, out, err = run(live, "components", "rebind", bound, "tank", "f7")
    assert (code, err) == (0, "")
    assert out.splitlines()[0] == f"tank of {bound} bound to unit f7" and "components re-identified" in out
    assert {c.id: c.unit_id for c in client.read_asset(bound).components} == {"rotor": "f4", "tank": "f7"}
    assert "rebound to unit f7" in run(live, "life-records", bound, "tank")[1]
    code, out, _ = run(live, "components", "rebind", bound, "tank", "--unbind")
    assert code == 0 and "unbound from its unit" in out
    assert {c.id: c.unit_id for c in client.read_asset(bound).components} == {"rotor": "f4", "tank": None}
    code, _, err = run(live, "components", "rebind", bound, "tank", "f99")
    assert code == 3 and "body.unit_id" in err


def test_loads_commands_and_rul_under_a_planned_duty(live: LiveServer, client: ResonanceClient,
                                                     tmp_path: Path) -> None:
    aid = _asset(client, "cli loads")
    client.post_measurements(aid, [{"component": c, "cycles": x, "value": v} for c, x, v in readings(10)])
    last = client.read_asset_state(aid).components[0].cycles
    csv = tmp_path / "loads.csv"
    csv.write_text("component,cycles,kind,value,stress_ratio,id\n"
                   f"c1,{last / 2!r},delta_sigma_mpa,90,0.1,hist-1\n"  # before the last reading: a replay
                   f"c1,{last + 500!r},delta_sigma_mpa,90,,hist-2\n")  # a usage report: the clock moves
    code, out, err = run(live, "loads", "push", aid, str(csv))
    assert (code, err) == (0, "")
    assert out.splitlines() == ["2 applied, 0 duplicates; replayed: c1",
                                f"clock (as_of_cycles): c1 {last + 500:,.0f} cycles"]
    code, out, _ = run(live, "loads", "push", aid, str(csv), "--json")  # again: stored, counted as duplicates
    assert code == 0 and (json.loads(out)["applied"], json.loads(out)["duplicates"]) == (0, 2)
    code, out, _ = run(live, "loads", "list", aid, "--json")
    listed = json.loads(out)
    assert code == 0 and [r["id"] for r in listed["items"]] == ["hist-1", "hist-2"]
    assert "Δσ 90 MPa" in run(live, "loads", "list", aid, "--component", "c1")[1]

    code, out, _ = run(live, "rul", aid)
    assert code == 0 and f"{last + 500:,.0f}" in out
    assert out.splitlines()[-1] == "assumed duty: until failure at Δσ 90 MPa"
    duty = tmp_path / "duty.json"
    duty.write_text(json.dumps([{"cycles": 1000, "load": {"delta_sigma_mpa": 80}},
                                {"spectrum": [{"share": 0.8, "load": {"delta_sigma_mpa": 75}},
                                              {"share": 0.2, "load": {"delta_sigma_mpa": 90}}]}]))
    code, out, err = run(live, "rul", aid, "--duty", str(duty), "--json")
    assert (code, err) == (0, "")
    forecast = AssetRul.model_validate_json(out)
    assert forecast == client.post_forecast(aid, json.loads(duty.read_text()))
    code, out, _ = run(live, "rul", aid, "--duty", str(duty))
    assert code == 0 and out.splitlines()[-1] == ("assumed duty: 1,000 cycles at Δσ 80 MPa, then until failure at "
                                                  "80 % Δσ 75 MPa + 20 % Δσ 90 MPa")
    duty.write_text(json.dumps({"future_duty": [{"load": {"delta_p_n": 1000}}]}))
    code, out, err = run(live, "rul", aid, "--duty", str(duty))
    assert (code, out) == (3, "") and "HTTP 422" in err and "does not fit geometry 'infinite_plate'" in err

    bad = tmp_path / "bad.csv"
    bad.write_text("component,cycles,delta_p_n\nc1,99999,13200\n")
    code, out, err = run(live, "loads", "push", aid, str(bad))
    assert (code, out) == (3, "") and "HTTP 422" in err and f"(line 2 of {bad})" in err
    first = listed["items"][0]["record_id"]
    code, out, _ = run(live, "loads", "delete", aid, str(first))
    assert code == 0 and out.splitlines()[0] == f"deleted load record {first} of asset {aid}; replayed: c1"
    code, _, err = run(live, "loads", "delete", aid, str(first))
    assert code == 3 and "HTTP 404" in err


def test_fleets_commands(live: LiveServer, client: ResonanceClient) -> None:
    """A fleet posted over HTTP is fitted, listed and shown by the command as the API answers."""
    with httpx.Client(base_url=live.url) as http:
        build_fleet(http, "cli-rotors", n=5)
    code, out, err = run(live, "fleets", "show", "cli-rotors")
    assert code == 3 and out == "" and "no succeeded prior fit" in err
    code, out, err = run(live, "fleets", "fit", "cli-rotors", "--json")
    assert (code, err) == (0, ""), err
    fit = FleetFitPublic.model_validate_json(out)
    assert fit.status == "succeeded" and fit.n_components == 5
    assert client.read_fleet_prior("cli-rotors") == fit
    code, out, _ = run(live, "fleets", "show", "cli-rotors")
    assert code == 0 and out.startswith(f"fleet cli-rotors: fit {fit.id}, 5 components")
    assert f"{fit.mean[0]:.5g}" in out and "measurement noise" in out and "check on its own members" in out
    code, out, _ = run(live, "fleets", "list")
    assert code == 0 and any("cli-rotors" in line and fit.id in line for line in out.splitlines())
    code, out, err = run(live, "fleets", "fit", "cli-nobody")
    assert code == 3 and "no components" in err


def test_openapi_command(live: LiveServer, tmp_path: Path) -> None:
    code, out, _ = run(live, "openapi")
    assert code == 0 and "readAssetRul" in out
    target = tmp_path / "openapi.json"
    assert run(live, "openapi", "--local", "-o", str(target))[0] == 0
    assert json.loads(target.read_text())["paths"].keys() == json.loads(out)["paths"].keys()


def test_serve_migrates_and_serves(tmp_path: Path) -> None:
    port = free_port()
    env = {**os.environ, "DATABASE_URL": f"sqlite:///{tmp_path / 'fresh.db'}", "LOG_LEVEL": "WARNING"}
    env.pop("PHM_API_KEYS", None)
    env.pop("PROMETHEUS_MULTIPROC_DIR", None)
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--log-level", "warning"],
                            cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        with ResonanceClient(f"http://127.0.0.1:{port}") as c:
            deadline = time.monotonic() + 60
            while True:
                try:
                    ready = c.readyz()
                    break
                except Exception:  # noqa: BLE001 - not listening yet
                    assert time.monotonic() < deadline and proc.poll() is None
                    time.sleep(0.2)
        assert ready.status == "ready"  # the fresh database was migrated to head
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)


def test_exit_codes(live: LiveServer, tmp_path: Path) -> None:
    assert run(live, "assets", "list")[0] == 0
    with pytest.raises(SystemExit) as usage:
        main(["rul"])  # no asset
    assert usage.value.code == 2
    code, out, err = run(live, "assets", "show", MISSING)
    assert (code, out) == (3, "")
    assert err.startswith("HTTP 404: Not Found") and MISSING in err
    bad = tmp_path / "asset.json"
    bad.write_text(json.dumps({"name": "x", "components": []}))
    code, _, err = run(live, "assets", "create", str(bad))
    assert code == 3 and "Unprocessable Content" in err and "body.components" in err
    code, _, err = run(live, "assets", "create", str(tmp_path / "absent.json"))
    assert code == 2 and "cannot read" in err
    out, err_io = io.StringIO(), io.StringIO()
    code = main(["assets", "list", "--url", f"http://127.0.0.1:{free_port()}", "--retries", "0"],
                stdout=out, stderr=err_io)
    assert code == 4 and "failed" in err_io.getvalue()
    # the installed console script, as an operator runs it
    script = Path(sys.executable).with_name("resonance")
    if script.exists():
        done = subprocess.run(check=False, args=[str(script), "assets", "show", MISSING, "--url", live.url],
                              capture_output=True, text=True, timeout=60)
        assert done.returncode == 3 and "Not Found" in done.stderr
        unknown = subprocess.run(check=False, args=[str(script), "frobnicate"], capture_output=True, timeout=60)
        assert unknown.returncode == 2


def test_push_refused_readings_stop_or_are_skipped(live: LiveServer, client: ResonanceClient, tmp_path: Path) -> None:
    aid = _asset(client, "refused")
    rows = readings(30)
    rows[20] = (rows[20][0], rows[20][1], rows[20][2] * 1000)  # millimetres: impossible
    csv = write_csv(tmp_path / "r.csv", rows)
    code, _, err = run(live, "measurements", "push", aid, str(csv), "--batch-size", "10", "--no-progress")
    assert code == 3 and "line 22 of" in err and "20 of 30 readings were sent" in err
    assert client.list_measurements(aid).total == 20
    code, out, err = run(live, "measurements", "push", aid, str(csv), "--batch-size", "10", "--no-progress",
                         "--skip-refused", "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert (summary["applied"], summary["already_stored"], len(summary["refused"])) == (9, 20, 1)
    assert summary["refused"][0]["line"] == 22
    assert client.list_measurements(aid).total == 29


def test_push_refuses_a_file_that_disagrees_with_what_is_stored(live: LiveServer, client: ResonanceClient,
                                                                 tmp_path: Path) -> None:
    aid = _asset(client, "disagrees")
    rows = readings(10)
    client.post_measurements(aid, [{"component": c, "cycles": x, "value": v} for c, x, v in rows[:5]])
    changed = list(rows)
    changed[2] = (rows[2][0], rows[2][1], rows[2][2] + 0.0001)
    csv = write_csv(tmp_path / "r.csv", changed)
    code, _, err = run(live, "measurements", "push", aid, str(csv), "--no-progress")
    assert code == 3 and "line 4:" in err and "nothing was sent" in err
    assert client.list_measurements(aid).total == 5
    # the stored ones (sent without ids by someone else) are recognised, the rest sent
    code, out, _ = run(live, "measurements", "push", aid, str(write_csv(tmp_path / "ok.csv", rows)), "--json")
    assert code == 0 and (json.loads(out)["already_stored"], json.loads(out)["applied"]) == (5, 5)


def test_push_ndjson_with_ids_and_retracted_rows(live: LiveServer, client: ResonanceClient, tmp_path: Path) -> None:
    aid = _asset(client, "ndjson")
    rows = [{"component": c, "cycles": x, "value": v, "id": f"n{i}"} for i, (c, x, v) in enumerate(readings(12))]
    path = tmp_path / "r.ndjson"
    path.write_text("\n".join(json.dumps(r) for r in rows[:8]) + "\n")
    assert run(live, "measurements", "push", aid, str(path), "--no-progress")[0] == 0
    seq = client.list_measurements(aid).items[3].seq
    client.retract_measurement(aid, seq)
    path.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    code, out, _ = run(live, "measurements", "push", aid, str(path), "--json")
    summary = json.loads(out)
    assert code == 0 and (summary["applied"], summary["already_stored"], summary["retracted"]) == (4, 7, 1)
    assert {m.id for m in client.iter_measurements(aid)} == {r["id"] for r in rows} - {"n3"}


def test_push_shows_progress_with_rate_and_rul(live: LiveServer, client: ResonanceClient, tmp_path: Path) -> None:
    aid = _asset(client, "progress")
    csv = write_csv(tmp_path / "r.csv", readings(300))
    code, _, err = run(live, "measurements", "push", aid, str(csv), "--batch-size", "50")
    assert code == 0
    assert "300/300" in err and "meas/s" in err and "RUL median" in err and "cycles" in err


def _stored(client: ResonanceClient, aid: str) -> int:
    return client.list_measurements(aid, limit=1).total


def test_a_10000_row_push_killed_part_way_and_resumed_stores_each_row_once(
        live: LiveServer, client: ResonanceClient, tmp_path: Path) -> None:
    aid = _asset(client, "resume")
    rows = readings(10_000)
    csv = write_csv(tmp_path / "readings.csv", rows)  # no ids: the command derives them
    argv = [sys.executable, "-m", "app.cli", "measurements", "push", aid, str(csv), "--url", live.url,
            "--batch-size", "250", "--no-progress", "--json"]
    env = {k: v for k, v in os.environ.items() if k not in ("RESONANCE_URL", "RESONANCE_API_KEY")}
    first = subprocess.Popen(argv, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while _stored(client, aid) < 2500 and time.monotonic() < deadline and first.poll() is None:
            time.sleep(0.02)
        os.killpg(first.pid, signal.SIGKILL)
        first.wait(timeout=10)
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
        first.communicate()
    part = _stored(client, aid)
    while True:  # a batch the service was applying when its client died is committed whole, or not at all
        time.sleep(0.5)
        now = _stored(client, aid)
        if now == part:
            break
        part = now
    assert first.returncode == -signal.SIGKILL and 0 < part < len(rows), part

    second = subprocess.run(check=False, args=argv, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert second.returncode == 0, second.stderr
    summary = json.loads(second.stdout)
    assert (summary["already_stored"], summary["applied"], summary["duplicates"]) == (part, len(rows) - part, 0)

    stored = list(client.iter_measurements(aid))
    assert len(stored) == len(rows)
    assert [(m.component, m.cycles, m.value) for m in stored] == [(c, x, v) for c, x, v in rows]
    assert [m.id for m in stored] == [row_id(c, x, v) for c, x, v in rows]
    assert client.read_asset_history(aid, limit=1).total == len(rows)

    third = subprocess.run(check=False, args=argv, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert third.returncode == 0
    assert (json.loads(third.stdout)["applied"], json.loads(third.stdout)["already_stored"]) == (0, len(rows))
    assert _stored(client, aid) == len(rows)
