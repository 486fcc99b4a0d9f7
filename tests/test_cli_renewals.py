"""``resonance renew``, ``renewals list|delete``, ``life-records``, ``components rebind`` and ``--life`` on
``measurements list`` and ``history``, against a mocked service (httpx.MockTransport, no network). The same
commands against a live service: tests/client/test_cli_live.py."""

from __future__ import annotations

import json
from typing import Any

import pytest

from app.cli import main
from tests.helpers import MockService, run_cli


def _summary(mean: float, sd: float) -> dict:
    return {"mean": mean, "sd": sd, "q025": mean - 2 * sd, "q50": mean, "q975": mean + 2 * sd}


def _state(life: int = 2, start: float = 1050.0, cid: str = "c1", n: int = 400) -> dict:
    return {"id": cid, "cycles": start, "as_of_cycles": start, "n_particles": n, "ess": 400.0, "life": life,
            "life_start_cycles": start, "crack_m": _summary(0.001, 0.0001), "log10_c": _summary(-9.82, 0.05),
            "m": _summary(3.8, 0.04), "margin_m": _summary(0.03, 0.0001), "disturbance": {"u": 0.0, "se": 0.0},
            "outside_validity": False}


def _renewal(record_id: int = 12, kind: str = "repair", note: str | None = "weld repair", life: int = 2) -> dict:
    return {"record_id": record_id, "component": "c1", "kind": "renewal", "cycles": 1050.0, "life": life,
            "after_cycles": 1000.0, "created_at": "2026-12-26T10:00:00Z", "renewal": kind,
            "crack_m": {"mean": 0.001, "sd": 0.0001}, "note": note}


def _reconfiguration(record_id: int = 13, cause: str = "rebinding", **extra: Any) -> dict:
    return {"record_id": record_id, "component": "c1", "kind": "reconfiguration", "cycles": 1200.0, "life": 2,
            "after_cycles": 1200.0, "created_at": "2026-12-26T11:00:00Z", "cause": cause,
            "n_particles": {"before": 400, "after": 360}, "disturbance_scale": {"before": 0.1, "after": 0.08},
            **extra}


PROBLEM_409 = {"type": "urn:resonance:problem:conflict", "title": "Conflict", "status": 409,
               "detail": "component 'c1' has readings up to 1000 cycles; a renewal must come after its last reading "
                         "(retract the later readings first)",
               "errors": [{"loc": ["body", "cycles"], "msg": "not after the last reading at 1000"}]}


# --- renew ---------------------------------------------------------------------------------------------

def test_renew_sends_the_crack_in_metres_and_prints_the_record_and_the_new_life() -> None:
    service = MockService((201, {"record": _renewal(), "duplicate": False, "state": _state()}))
    code, out, err = run_cli(["renew", "A", "c1", "--kind", "repair", "--cycles", "1050", "--crack-mm", "1.0",
                           "--crack-sd-mm", "0.1", "--note", "weld repair"], service)
    assert (code, err) == (0, "")
    (req,) = service.requests
    assert (req.method, req.url.path) == ("POST", "/v1/assets/A/components/c1/renewals")
    # exactly the metres typed in mm: 0.1 mm is 0.0001 m, not 0.1 / 1000 = 1.0000000000000002e-04
    assert json.loads(req.content) == {"cycles": 1050.0, "kind": "repair", "crack_m": {"mean": 0.001, "sd": 0.0001},
                                       "note": "weld repair"}
    assert out.splitlines() == [
        "stored renewal 12 of c1 at 1,050 cycles (repair): crack 1 mm (sd 0.1 mm); note: weld repair",
        "c1 is in life 2 from 1,050 cycles: crack 1 mm (sd 0.1 mm) at 1,050 cycles, log10 C -9.82, m 3.8, "
        "400 particles"]


def test_renew_without_sd_or_note_sends_neither() -> None:
    record = {**_renewal(kind="replace", note=None), "crack_m": {"mean": 0.0005, "sd": 0.0}}
    service = MockService((201, {"record": record, "duplicate": False, "state": _state()}))
    code, out, _ = run_cli(["renew", "A", "c1", "--kind", "replace", "--cycles", "1050", "--crack-mm", "0.5"], service)
    assert code == 0
    assert json.loads(service.requests[0].content) == {"cycles": 1050.0, "kind": "replace",
                                                       "crack_m": {"mean": 0.0005}}
    assert out.splitlines()[0] == "stored renewal 12 of c1 at 1,050 cycles (replace): crack 0.5 mm (fixed)"


def test_renew_again_says_it_was_stored_already() -> None:
    service = MockService((200, {"record": _renewal(), "duplicate": True, "state": _state()}))
    code, out, _ = run_cli(["renew", "A", "c1", "--kind", "repair", "--cycles", "1050", "--crack-mm", "1",
                         "--crack-sd-mm", "0.1", "--note", "weld repair"], service)
    assert code == 0 and out.splitlines()[0] == ("already stored, nothing changed: renewal 12 of c1 at 1,050 cycles "
                                                 "(repair): crack 1 mm (sd 0.1 mm); note: weld repair")
    code, out, _ = run_cli(["renew", "A", "c1", "--kind", "repair", "--cycles", "1050", "--crack-mm", "1", "--json"],
                        service)
    assert code == 0 and json.loads(out)["duplicate"] is True and json.loads(out)["record"]["record_id"] == 12


def test_a_refused_renewal_prints_the_problem_and_exits_3() -> None:
    service = MockService((409, PROBLEM_409))
    code, out, err = run_cli(["renew", "A", "c1", "--kind", "repair", "--cycles", "900", "--crack-mm", "1"], service)
    assert (code, out) == (3, "")
    assert "HTTP 409: Conflict" in err and "a renewal must come after its last reading" in err
    assert "body.cycles: not after the last reading at 1000" in err


@pytest.mark.parametrize(("extra", "message"), [
    (["--crack-mm", "0"], "--crack-mm must be more than 0"),
    (["--crack-mm", "1", "--crack-sd-mm", "-0.1"], "--crack-sd-mm must be 0 or more"),
    (["--crack-mm", "1", "--cycles", "nan"], "--cycles must be a finite number"),
])
def test_renew_refuses_a_bad_crack_locally(extra: list[str], message: str) -> None:
    service = MockService((201, {}))
    code, _, err = run_cli(["renew", "A", "c1", "--kind", "repair", "--cycles", "1050", *extra], service)
    assert code == 2 and message in err and service.requests == []


def test_renew_usage_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    for argv in (["renew", "A", "c1", "--kind", "weld", "--cycles", "1", "--crack-mm", "1"],
                 ["renew", "A", "c1", "--kind", "repair", "--cycles", "1"],
                 ["renew", "A", "c1", "--kind", "repair", "--cycles", "1", "--crack-mm", "one"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
    assert "not a number of millimetres: 'one'" in capsys.readouterr().err


# --- renewals list|delete and life-records ------------------------------------------------------------------

def test_renewals_list_shows_each_renewal_in_mm() -> None:
    service = MockService((200, {"items": [_renewal(), _renewal(14, "replace", None, 3)], "total": 2}))
    code, out, _ = run_cli(["renewals", "list", "A", "c1"], service)
    assert code == 0
    assert service.requests[0].url.path == "/v1/assets/A/components/c1/renewals"
    assert "renewals of c1 of A (2, oldest first)" in out
    row = next(line for line in out.splitlines() if line.lstrip("│ ").startswith("12 "))
    assert [cell.strip() for cell in row.split("│")[1:9]] == ["12", "1,050", "2", "repair", "1", "0.1", "1,000",
                                                              "weld repair"]
    code, out, _ = run_cli(["renewals", "list", "A", "c1", "--json"], service)
    assert code == 0 and json.loads(out)["total"] == 2


def test_renewals_delete_prints_what_was_deleted_and_the_life_the_component_is_back_in() -> None:
    service = MockService((200, {"record": _renewal(), "duplicate": False, "state": _state(life=1, start=0.0)}))
    code, out, _ = run_cli(["renewals", "delete", "A", "c1", "12"], service)
    assert code == 0
    (req,) = service.requests
    assert (req.method, req.url.path) == ("DELETE", "/v1/assets/A/components/c1/renewals/12")
    assert out.splitlines()[0] == ("deleted renewal 12 of c1 at 1,050 cycles (repair): crack 1 mm (sd 0.1 mm); "
                                   "note: weld repair")
    assert out.splitlines()[1].startswith("c1 is in life 1 from 0 cycles")
    conflict = MockService((409, {"title": "Conflict", "status": 409,
                              "detail": "life 2 of component 'c1' has 3 reading(s); retract them first"}))
    code, _, err = run_cli(["renewals", "delete", "A", "c1", "12"], conflict)
    assert code == 3 and "has 3 reading(s)" in err
    with pytest.raises(SystemExit) as exc:
        main(["renewals", "delete", "A", "c1", "twelve"])
    assert exc.value.code == 2


def test_life_records_describe_renewals_and_reconfigurations() -> None:
    items = [_renewal(), _reconfiguration(unit_id="f7", system_id="sys-1"),
             _reconfiguration(14, "revision", system_id="sys-1", revision=3, unit_id="f7"),
             _reconfiguration(15, unit_id=None, system_id="sys-1")]
    service = MockService((200, {"items": items, "total": 4}))
    code, out, _ = run_cli(["life-records", "A", "c1"], service)
    assert code == 0 and service.requests[0].url.path == "/v1/assets/A/components/c1/life-records"
    assert "life records of c1 of A (4, oldest first)" in out
    assert "repair, crack 1 mm (sd 0.1 mm); weld repair" in out
    assert "rebound to unit f7, particles 400 -> 360, disturbance scale 0.1 -> 0.08" in out
    assert "revision 3 of system sys-1, particles 400 -> 360" in out
    assert "unbound from its unit, particles" in out


# --- components rebind ----------------------------------------------------------------------------------------

def _rebound(unit: str | None = "f7") -> dict:
    return {"reidentified": [
        {"asset_id": "A", "component": "rotor", "unit_id": "f4", "n_particles": {"before": 600, "after": 640},
         "disturbance_scale": {"before": 0.1, "after": 0.09}, "kept": False, "unit_removed": False},
        {"asset_id": "A", "component": "tank", "unit_id": unit, "n_particles": {"before": 600, "after": 560},
         "disturbance_scale": {"before": 0.2, "after": 0.15}, "kept": False, "unit_removed": False}],
        "state": _state(life=1, start=600.0, cid="tank", n=560)}


def test_components_rebind_sends_the_unit_and_prints_the_re_identified_components() -> None:
    service = MockService((200, _rebound()))
    code, out, err = run_cli(["components", "rebind", "A", "tank", "f7"], service)
    assert (code, err) == (0, "")
    (req,) = service.requests
    assert (req.method, req.url.path) == ("PATCH", "/v1/assets/A/components/tank")
    assert json.loads(req.content) == {"unit_id": "f7"}
    lines = out.splitlines()
    assert lines[0] == "tank of A bound to unit f7"
    assert "components re-identified" in out and "600 -> 560" in out and "600 -> 640" in out
    assert lines[-1] == "tank: 560 particles from 600 cycles on, crack 0.001 m (sd 0.0001)"


def test_components_rebind_to_another_system_and_unbind() -> None:
    service = MockService((200, _rebound()), (200, _rebound(None)))
    code, out, _ = run_cli(["components", "rebind", "A", "tank", "f7", "--system", "sys-2"], service)
    assert code == 0 and out.splitlines()[0] == "tank of A bound to unit f7 of system sys-2"
    code, out, _ = run_cli(["components", "rebind", "A", "tank", "--unbind"], service)
    assert code == 0 and out.splitlines()[0] == "tank of A unbound from its unit" and "(unbound)" in out
    assert [json.loads(r.content) for r in service.requests] == [{"unit_id": "f7", "system_id": "sys-2"},
                                                                 {"unit_id": None}]


@pytest.mark.parametrize("argv", [["components", "rebind", "A", "tank"],
                                  ["components", "rebind", "A", "tank", "f7", "--unbind"]])
def test_components_rebind_needs_a_unit_or_unbind(argv: list[str]) -> None:
    service = MockService((200, _rebound()))
    code, _, err = run_cli(argv, service)
    assert code == 2 and "give a UNIT_ID or --unbind" in err and service.requests == []


def test_a_refused_rebinding_names_the_field() -> None:
    problem = {"title": "Unprocessable Content", "status": 422, "detail": "unit 'f99' is not a unit of system sys-1",
               "errors": [{"loc": ["body", "unit_id"], "msg": "unit 'f99' is not a unit of system sys-1"}]}
    code, _, err = run_cli(["components", "rebind", "A", "tank", "f99"], MockService((422, problem)))
    assert code == 3 and "HTTP 422" in err and "body.unit_id: unit 'f99' is not a unit of system sys-1" in err


# --- --life on the listings -------------------------------------------------------------------------------

def _reading(seq: int, life: int) -> dict:
    return {"seq": seq, "component": "c1", "cycles": 1000.0 + seq, "value": 0.001,
            "received_at": "2026-12-26T10:00:00Z", "life": life}


def test_measurements_list_and_history_take_life() -> None:
    service = MockService((200, {"items": [_reading(11, 2)], "total": 1}))
    code, out, _ = run_cli(["measurements", "list", "A", "--life", "2"], service)
    assert code == 0 and "measurements (1 of 1), life 2" in out
    assert dict(service.requests[0].url.params) == {"life": "2", "limit": "100", "offset": "0"}
    row = next(line for line in out.splitlines() if "1,011" in line)
    assert [cell.strip() for cell in row.split("│")[1:4]] == ["11", "c1", "2"]

    item = {"component": "c1", "seq": 11, "cycles": 1011.0, "crack_m": _summary(0.001, 0.0001), "life": 2,
            "log10_c": _summary(-9.8, 0.1), "m": _summary(3.8, 0.1), "disturbance": {"u": 0.0}, "ess": 300.0}
    history = MockService((200, {"items": [item], "total": 7}))
    code, out, _ = run_cli(["history", "A", "--life", "2", "--last", "1"], history)
    assert code == 0 and "history of A, life 2 (rows 7–7 of 7)" in out
    assert [r.url.params.get("life") for r in history.requests] == ["2", "2"]
    assert history.requests[-1].url.params["offset"] == "6"
    assert "life" not in run_cli(["history", "A"], history)[1].splitlines()[0].split("(")[0]
    assert "life" not in history.requests[-1].url.params


@pytest.mark.parametrize("argv", [["measurements", "list", "A", "--life", "0"], ["history", "A", "--life", "0"]])
def test_a_life_below_1_is_a_usage_error(argv: list[str]) -> None:
    service = MockService((200, {"items": [], "total": 0}))
    code, _, err = run_cli(argv, service)
    assert code == 2 and "--life must be 1 or more" in err and service.requests == []


def test_help_lists_the_renewal_commands(capsys: pytest.CaptureFixture[str]) -> None:
    for argv, words in ((["--help"], ("renew", "renewals", "life-records", "components")),
                        (["renewals", "--help"], ("list", "delete")), (["components", "--help"], ("rebind",)),
                        (["renew", "--help"], ("--kind", "--cycles", "--crack-mm", "--crack-sd-mm", "--note"))):
        with pytest.raises(SystemExit):
            main(argv)
        text = capsys.readouterr().out
        assert all(word in text for word in words), (argv, text)
