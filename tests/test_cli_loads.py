"""``resonance loads push|list|delete`` and ``resonance rul [--duty]`` against a mocked service
(httpx.MockTransport, no network). The same commands against a live service:
tests/client/test_cli_live.py."""

from __future__ import annotations

import io
import json
from pathlib import Path

import httpx
import pytest

from app.cli import main
from tests.helpers import MockService, run_cli


def _summary(mean: float, sd: float) -> dict:
    return {"mean": mean, "sd": sd, "q025": mean - 2 * sd, "q50": mean, "q975": mean + 2 * sd}


STATE = {"asset_id": "A", "components": [
    {"id": "c1", "cycles": 600.0, "as_of_cycles": 26000.0, "n_particles": 200, "ess": 150.0,
     "crack_m": _summary(0.012, 0.001), "log10_c": _summary(-10.0, 0.2), "m": _summary(4.0, 0.2),
     "margin_m": _summary(0.03, 0.001), "disturbance": {"u": 0.0, "se": 0.0}, "outside_validity": False}]}
PROBLEM_422 = {"type": "urn:resonance:problem:validation-error", "title": "Unprocessable Content", "status": 422,
               "detail": "load kind 'delta_p_n' does not fit geometry 'infinite_plate', which takes delta_sigma_mpa",
               "errors": [{"loc": ["body", "loads", 1, "load"],
                           "msg": "load kind 'delta_p_n' does not fit geometry 'infinite_plate', which takes "
                                  "delta_sigma_mpa"}]}


def _applied(applied: int, duplicates: int = 0, replayed: list[str] | None = None) -> dict:
    return {"applied": applied, "duplicates": duplicates, "replayed": replayed or [], "state": STATE}


def _csv(tmp_path: Path, text: str, name: str = "loads.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# --- loads push -------------------------------------------------------------------------------------

def test_push_sends_the_rows_as_load_records_in_batches_and_sums_the_answers(tmp_path: Path) -> None:
    path = _csv(tmp_path, "component,cycles,kind,value,stress_ratio,id\n"
                          "# the historian's export\n"
                          "c1,20000,delta_p_n,13200,0.1,hist-q3\n"
                          "\n"
                          "c1, 26000, delta_p_n, 13200, ,\n"
                          "c1,30000,delta_sigma_mpa,80.5,,hist-q5\n")
    service = MockService((200, _applied(2, replayed=["c1"])), (200, _applied(0, duplicates=1, replayed=["c1"])))
    code, out, err = run_cli(["loads", "push", "A", str(path), "--batch-size", "2"], service)
    assert (code, err) == (0, "")
    assert [(r.method, r.url.path) for r in service.requests] == [("POST", "/v1/assets/A/loads")] * 2
    assert service.bodies() == [
        {"loads": [{"component": "c1", "cycles": 20000.0, "load": {"delta_p_n": 13200.0}, "stress_ratio": 0.1,
                    "id": "hist-q3"},
                   {"component": "c1", "cycles": 26000.0, "load": {"delta_p_n": 13200.0}}]},
        {"loads": [{"component": "c1", "cycles": 30000.0, "load": {"delta_sigma_mpa": 80.5}, "id": "hist-q5"}]}]
    assert out.splitlines() == ["2 applied, 1 duplicates; replayed: c1", "clock (as_of_cycles): c1 26,000 cycles"]


def test_push_takes_one_column_per_kind_and_prints_json(tmp_path: Path) -> None:
    path = _csv(tmp_path, "component,cycles,delta_sigma_mpa,delta_p_n\nc1,100,80,\nc1,200,,13200\n")
    service = MockService((200, _applied(2)))
    code, out, _ = run_cli(["loads", "push", "A", str(path), "--json"], service)
    assert code == 0
    assert [r["load"] for r in service.bodies()[0]["loads"]] == [{"delta_sigma_mpa": 80.0}, {"delta_p_n": 13200.0}]
    assert json.loads(out) == {"asset_id": "A", "rows": 2, "batches": 1, "applied": 2, "duplicates": 0,
                               "replayed": [], "as_of_cycles": {"c1": 26000.0}}


def test_push_sends_batches_of_at_most_5000(tmp_path: Path) -> None:
    rows = "".join(f"c1,{k},delta_sigma_mpa,80\n" for k in range(1, 5003))
    path = _csv(tmp_path, "component,cycles,kind,value\n" + rows)
    service = MockService((200, _applied(5000)), (200, _applied(2)))
    code, out, _ = run_cli(["loads", "push", "A", str(path)], service)
    assert code == 0 and out.startswith("5002 applied, 0 duplicates; replayed: none")
    assert [len(b["loads"]) for b in service.bodies()] == [5000, 2]
    code, _, err = run_cli(["loads", "push", "A", str(path), "--batch-size", "5001"], MockService((200, {})))
    assert code == 2 and "--batch-size must be between 1 and 5000" in err


@pytest.mark.parametrize(("text", "message"), [
    ("component,cycles,kind,value\nc1,100,delta_sigma_mpa,80\nc1,200,delta_sigma,80\n",
     "line 3: kind: 'delta_sigma' is not delta_sigma_mpa or delta_p_n"),
    ("component,cycles,kind,value\nc1,100,delta_sigma_mpa,80\nc1,two hundred,delta_sigma_mpa,80\n",
     "line 3: cycles: 'two hundred' is not a number"),
    ("component,cycles,kind,value\nc1,100,delta_sigma_mpa,\n", "line 2: value: missing"),
    ("component,cycles,kind,value\nc1,100,delta_sigma_mpa,inf\n", "line 2: value: 'inf' is not a finite number"),
    ("component,cycles,kind,value\nc1,-5,delta_sigma_mpa,80\n", "line 2: cycles: Input should be greater than"),
    ("component,cycles,kind,value,stress_ratio\nc1,5,delta_sigma_mpa,80,1.5\n", "line 2: stress_ratio: Input should"),
    ("component,cycles,kind,value\nc1,5,delta_sigma_mpa,80,9\n", "line 2: more fields than the header names"),
    ("component,cycles,delta_sigma_mpa,delta_p_n\nc1,5,80,13200\n",
     "line 2: give exactly one of delta_sigma_mpa and delta_p_n"),
    ("component,cycles,kind,value\nc1,5,delta_sigma_mpa,80\nc1,5,delta_sigma_mpa,85\n",
     "line 3: 'c1' has another record at cycles 5 on line 2"),
    ("component,cycles,kind,value,id\nc1,5,delta_sigma_mpa,80,h\nc1,6,delta_sigma_mpa,80,h\n",
     "line 3: id 'h' names another record on line 2"),
    ("component,cycles,value\nc1,5,80\n", "names value without kind"),
    ("component,cycles\nc1,5\n", "no load column"),
    ("component,kind,value\nc1,delta_p_n,5\n", "missing: cycles"),
    ("component,cycles,kind,value,delta_p_n\nc1,5,delta_p_n,5,\n", "names both kind,value and delta_p_n"),
    ("component,cycles,kind,value,note\nc1,5,delta_p_n,5,x\n", "unknown CSV column(s) note"),
    ("component,cycles,kind,value\n# nothing yet\n", "holds no load records"),
])
def test_a_bad_file_names_its_line_and_sends_nothing(tmp_path: Path, text: str, message: str) -> None:
    path = _csv(tmp_path, text)
    service = MockService((200, _applied(1)))
    code, out, err = run_cli(["loads", "push", "A", str(path)], service)
    assert (code, out, service.requests) == (2, "", [])
    assert message in err and str(path) in err


def test_a_missing_file_is_a_usage_error(tmp_path: Path) -> None:
    code, _, err = run_cli(["loads", "push", "A", str(tmp_path / "absent.csv")], MockService((200, {})))
    assert code == 2 and "cannot read" in err


def test_a_refused_batch_is_printed_as_the_problem_with_the_line_at_fault(tmp_path: Path) -> None:
    path = _csv(tmp_path, "component,cycles,kind,value\nc1,100,delta_sigma_mpa,80\nc1,200,delta_sigma_mpa,80\n"
                          "c1,300,delta_sigma_mpa,80\nc1,400,delta_p_n,13200\n")
    service = MockService((200, _applied(2)), (422, PROBLEM_422))
    code, out, err = run_cli(["loads", "push", "A", str(path), "--batch-size", "2"], service)
    assert (code, out) == (3, "") and len(service.requests) == 2
    lines = err.splitlines()
    assert lines[0] == "HTTP 422: Unprocessable Content"
    assert lines[1] == PROBLEM_422["detail"]
    # the second batch's item 1 is the file's line 5
    assert lines[2] == f"  body.loads.1.load: {PROBLEM_422['errors'][0]['msg']} (line 5 of {path})"
    assert lines[3].startswith("nothing of that batch was stored; the 2 of 4 records before it were. Fix the file")


def test_a_conflict_names_the_batch_and_a_server_error_exits_4(tmp_path: Path) -> None:
    path = _csv(tmp_path, "component,cycles,kind,value\nc1,100,delta_sigma_mpa,80\nc1,200,delta_sigma_mpa,80\n")
    conflict = {"type": "urn:resonance:problem:conflict", "title": "Conflict", "status": 409,
                "detail": "component 'c1' has a load record at 200 cycles already; PATCH or DELETE it to change it"}
    code, _, err = run_cli(["loads", "push", "A", str(path)], MockService((409, conflict)))
    assert code == 3 and "HTTP 409: Conflict" in err and "at 200 cycles already" in err
    assert f"(in the batch of lines 2-3 of {path})" in err and "nothing of that batch was stored." in err
    busy = {"title": "Service Unavailable", "status": 503, "detail": "database unavailable"}
    service = MockService((503, busy))
    code, _, err = run_cli(["loads", "push", "A", str(path)], service)
    assert code == 4 and "database unavailable" in err
    assert len(service.requests) == 1  # records without ids: a 503 is not retried


def test_a_lost_service_says_how_far_the_push_got(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("app.client.RetryPolicy.delay", lambda self, attempt, response=None: 0.0)
    path = _csv(tmp_path, "component,cycles,kind,value,id\nc1,100,delta_sigma_mpa,80,a\nc1,200,delta_sigma_mpa,80,b\n")
    seen: list[httpx.Request] = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        if len(seen) == 1:
            return httpx.Response(200, json=_applied(1))
        raise httpx.ReadError("connection reset", request=request)

    out, err = io.StringIO(), io.StringIO()
    code = main(["loads", "push", "A", str(path), "--batch-size", "1", "--retries", "1"],
                transport=httpx.MockTransport(handler), stdout=out, stderr=err)
    assert code == 4 and len(seen) == 3  # every record has an id: the second batch was retried once
    assert "1 of 2 records were stored; run the same command again" in err.getvalue()


# --- loads list, delete ------------------------------------------------------------------------------

def test_list_shows_the_records_and_passes_the_component() -> None:
    page = {"items": [{"record_id": 7, "id": "hist-q3", "component": "rotor", "cycles": 20000.0,
                       "load": {"delta_p_n": 13200.0}, "stress_ratio": 0.1, "received_at": "2026-12-01T10:00:00Z"},
                      {"record_id": 9, "id": None, "component": "rotor", "cycles": 26000.0,
                       "load": {"delta_sigma_mpa": 82.5}, "stress_ratio": None,
                       "received_at": "2026-12-01T10:00:01Z"}], "total": 2}
    service = MockService((200, page))
    code, out, err = run_cli(["loads", "list", "A", "--component", "rotor"], service)
    assert (code, err) == (0, "")
    (req,) = service.requests
    assert (req.method, req.url.path, dict(req.url.params)) == (
        "GET", "/v1/assets/A/loads", {"component": "rotor", "limit": "100", "offset": "0"})
    assert "load records (2 of 2)" in out
    row = next(line for line in out.splitlines() if "hist-q3" in line)
    assert [c.strip() for c in row.strip("│ ").split("│")] == ["7", "rotor", "20,000", "ΔP 13,200 N", "0.1",
                                                                "hist-q3", "2026-12-01T10:00:00+00:00"]
    assert any("Δσ 82.5 MPa" in line and "26,000" in line for line in out.splitlines())
    code, out, _ = run_cli(["loads", "list", "A", "--json"], MockService((200, page)))
    assert code == 0 and json.loads(out)["items"][0]["record_id"] == 7


def test_delete_removes_the_record_and_says_what_was_replayed() -> None:
    service = MockService((200, _applied(1, replayed=["c1"])))
    code, out, _ = run_cli(["loads", "delete", "A", "7"], service)
    assert code == 0
    (req,) = service.requests
    assert (req.method, req.url.path) == ("DELETE", "/v1/assets/A/loads/7")
    assert out.splitlines() == ["deleted load record 7 of asset A; replayed: c1",
                                "clock (as_of_cycles): c1 26,000 cycles"]
    code, out, _ = run_cli(["loads", "delete", "A", "7"], MockService((200, _applied(1))))
    assert "no component replayed" in out
    missing = {"title": "Not Found", "status": 404, "detail": "asset 'A' has no load record 7"}
    code, out, err = run_cli(["loads", "delete", "A", "7"], MockService((404, missing)))
    assert (code, out) == (3, "") and "has no load record 7" in err


# --- rul, rul --duty ---------------------------------------------------------------------------------

def _block(duty: list[dict] | None, clock: float = 26000.0, censored: float = 0.0) -> dict:
    return {"cycles_now": clock, "as_of_cycles": clock, "assumed_duty": duty,
            "rul_cycles": {"mean": 69000.0, "median": 69842.0, "sd": 9000.0,
                           "quantiles": {"0.05": 43877.0, "0.5": 69842.0, "0.95": 115983.0}},
            "censored_fraction": censored,
            "eol_cycles": {"mean": 95000.0, "median": 95842.0, "sd": 9000.0, "quantiles": {}},
            "failure_probability": {"horizon_cycles": None, "p": 1.0},
            "reliability": [{"cycles": 0.0, "r": 1.0}], "histogram": {"edges": [0.0, 1.0], "counts": [1.0]}}


LATEST = [{"cycles": None, "load": {"delta_p_n": 13200.0}, "spectrum": None}]
PLANNED = [{"cycles": 10000.0, "load": {"delta_p_n": 13200.0}, "spectrum": None},
           {"cycles": None, "load": None,
            "spectrum": [{"share": 0.8, "load": {"delta_p_n": 12000.0}},
                         {"share": 0.2, "load": {"delta_p_n": 15000.0}}]}]


def _rul(duty: list[dict] | None, system_duty: list[dict] | None, components: tuple[str, ...] = ("rotor",)) -> dict:
    return {"asset_id": "A", "components": [{**_block(duty), "id": c} for c in components],
            "system": _block(system_duty)}


def _table_row(out: str, name: str) -> list[str]:
    row = next(line for line in out.splitlines() if line.startswith(f"│ {name} "))
    return [c.strip() for c in row.strip("│ ").split("│")]


def test_rul_shows_the_clock_and_the_duty_it_assumed() -> None:
    service = MockService((200, _rul(LATEST, None)))
    code, out, err = run_cli(["rul", "A"], service)
    assert (code, err) == (0, "")
    (req,) = service.requests
    assert (req.method, req.url.path) == ("GET", "/v1/assets/A/rul") and "quantiles" not in req.url.params
    header = next(line for line in out.splitlines() if "RUL median" in line)
    assert "clock (cycles)" in header
    assert _table_row(out, "rotor")[:3] == ["rotor", "26,000", "69,842"]
    assert out.splitlines()[-1] == "assumed duty: until failure at ΔP 13,200 N"


def test_rul_names_each_components_duty_when_they_differ_and_one_line_when_not() -> None:
    body = _rul(LATEST, None, components=("c1", "c2"))
    body["components"][1]["assumed_duty"] = [{"cycles": None, "load": {"delta_sigma_mpa": 90.0}, "spectrum": None}]
    code, out, _ = run_cli(["rul", "A"], MockService((200, body)))
    assert code == 0 and out.splitlines()[-2:] == ["assumed duty of c1: until failure at ΔP 13,200 N",
                                                   "assumed duty of c2: until failure at Δσ 90 MPa"]
    code, out, _ = run_cli(["rul", "A"], MockService((200, _rul(LATEST, None, components=("c1", "c2")))))
    assert out.splitlines()[-1] == "assumed duty (every component): until failure at ΔP 13,200 N"


def test_rul_of_a_service_without_a_clock_shows_cycles_now_and_no_duty() -> None:
    body = _rul(None, None)
    for block in (body["components"][0], body["system"]):
        del block["as_of_cycles"], block["assumed_duty"]
        block["cycles_now"] = 1000.0
    code, out, _ = run_cli(["rul", "A"], MockService((200, body)))
    assert code == 0 and _table_row(out, "rotor")[1] == "1,000" and "assumed duty" not in out


def test_rul_duty_posts_a_forecast_and_prints_the_table_with_the_duty(tmp_path: Path) -> None:
    duty = tmp_path / "duty.json"
    blocks = [{"cycles": 10000, "load": {"delta_p_n": 13200}},
              {"spectrum": [{"share": 0.8, "load": {"delta_p_n": 12000}},
                            {"share": 0.2, "load": {"delta_p_n": 15000}}]}]
    duty.write_text(json.dumps(blocks))
    service = MockService((200, _rul(PLANNED, PLANNED)))
    code, out, err = run_cli(["rul", "A", "--duty", str(duty), "--horizon", "50000", "--mode", "stochastic",
                           "--component", "rotor", "--quantiles", "0.05,0.5,0.95"], service)
    assert (code, err) == (0, "")
    (req,) = service.requests
    assert (req.method, req.url.path) == ("POST", "/v1/assets/A/forecasts")
    assert json.loads(req.content) == {"future_duty": blocks, "quantiles": [0.05, 0.5, 0.95],
                                       "horizon_cycles": 50000.0, "component": "rotor", "mode": "stochastic"}
    assert "under the planned duty of duty.json" in out and _table_row(out, "system")[:2] == ["system", "26,000"]
    assert out.splitlines()[-1] == ("assumed duty: 10,000 cycles at ΔP 13,200 N, then until failure at "
                                    "80 % ΔP 12,000 N + 20 % ΔP 15,000 N")


def test_rul_duty_reads_a_forecast_body_and_options_given_win(tmp_path: Path) -> None:
    duty = tmp_path / "forecast.json"
    duty.write_text(json.dumps({"future_duty": [{"load": {"delta_p_n": 12000}}], "quantiles": [0.5],
                                "mode": "stochastic"}))
    service = MockService((200, _rul(LATEST, LATEST)))
    assert run_cli(["rul", "A", "--duty", str(duty)], service)[0] == 0
    assert service.bodies() == [{"future_duty": [{"load": {"delta_p_n": 12000}}], "quantiles": [0.5],
                                 "mode": "stochastic"}]
    service = MockService((200, _rul(LATEST, LATEST)))
    code, out, _ = run_cli(["rul", "A", "--duty", str(duty), "--quantiles", "0.1,0.9", "--mode", "quadrature",
                         "--json"], service)
    assert code == 0 and json.loads(out)["system"]["assumed_duty"] == LATEST
    assert service.bodies() == [{"future_duty": [{"load": {"delta_p_n": 12000}}], "quantiles": [0.1, 0.9],
                                 "mode": "quadrature"}]


def test_a_long_duty_is_shortened_in_the_table_not_in_json() -> None:
    many = [{"cycles": 1000.0 * (k + 1), "load": {"delta_p_n": 13200.0}, "spectrum": None} for k in range(6)]
    code, out, _ = run_cli(["rul", "A"], MockService((200, _rul(many, None))))
    assert code == 0 and out.splitlines()[-1].endswith(", then … (6 blocks in all; --json shows them)")
    assert out.splitlines()[-1].count("cycles at") == 4


@pytest.mark.parametrize(("content", "message"), [
    ("{not json", "is not valid JSON"),
    ('{"duty": []}', "must hold a list of duty blocks, or an object with future_duty"),
    ('{"future_duty": [{"load": {"delta_p_n": 1}}], "seed": 4}', "unknown member(s) seed"),
    ("[]", "the future duty is a non-empty list of blocks"),
    ('[{"load": {"delta_p_n": 1}}, 5]', "the future duty is a non-empty list of blocks"),
])
def test_a_bad_duty_file_is_a_usage_error(tmp_path: Path, content: str, message: str) -> None:
    duty = tmp_path / "duty.json"
    duty.write_text(content)
    service = MockService((200, {}))
    code, out, err = run_cli(["rul", "A", "--duty", str(duty)], service)
    assert (code, out, service.requests) == (2, "", []) and message in err
    code, _, err = run_cli(["rul", "A", "--duty", str(tmp_path / "absent.json")], service)
    assert code == 2 and "cannot read" in err


def test_a_duty_the_service_refuses_is_printed_as_the_problem(tmp_path: Path) -> None:
    duty = tmp_path / "duty.json"
    duty.write_text(json.dumps([{"load": {"delta_p_n": 1000}}]))
    msg = ("future_duty[0].load.delta_p_n does not fit geometry 'infinite_plate', which takes its load as "
           "delta_sigma_mpa")
    problem = {"type": "urn:resonance:problem:validation-error", "title": "Unprocessable Content", "status": 422,
               "detail": msg, "errors": [{"loc": ["body", "future_duty"], "msg": msg}]}
    code, out, err = run_cli(["rul", "A", "--duty", str(duty)], MockService((422, problem)))
    assert (code, out) == (3, "")
    assert err.splitlines() == ["HTTP 422: Unprocessable Content", msg, f"  body.future_duty: {msg}"]
    code, _, err = run_cli(["rul", "A", "--duty", str(duty), "--quantiles", "half"], MockService((200, {})))
    assert code == 2 and "--quantiles: 'half' is not a comma-separated list of numbers" in err


def test_help_lists_the_loads_commands_and_the_csv_columns(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "loads" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["loads", "push", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for column in ("component", "cycles", "kind", "value", "delta_sigma_mpa", "delta_p_n", "stress_ratio", "id"):
        assert any(line.strip().startswith(column + " ") for line in text.splitlines()), column
    with pytest.raises(SystemExit):
        main(["rul", "--help"])
    assert "--duty FILE.json" in capsys.readouterr().out


def test_rul_says_each_components_life_once_one_was_renewed() -> None:
    body = _rul(LATEST, None, components=("c1", "c2"))
    code, out, _ = run_cli(["rul", "A"], MockService((200, body)))
    assert code == 0 and "life" not in next(line for line in out.splitlines() if "RUL median" in line)
    body["components"][1]["life"] = 3
    code, out, _ = run_cli(["rul", "A"], MockService((200, body)))
    assert code == 0 and "┃ life ┃" in next(line for line in out.splitlines() if "RUL median" in line)
    assert _table_row(out, "c1")[:3] == ["c1", "1", "26,000"]
    assert _table_row(out, "c2")[:3] == ["c2", "3", "26,000"]
    assert _table_row(out, "system")[:2] == ["system", "–"]
