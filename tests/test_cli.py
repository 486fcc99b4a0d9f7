"""The ``resonance`` command line against a mocked service (httpx.MockTransport, no network).

The same commands against a live service: tests/client/test_cli_live.py."""

from __future__ import annotations

import io
import json
from pathlib import Path

import httpx
import pytest

from app.cli import main

IMPORTED = {"id": "sys-1", "name": "A", "units": 1, "couplings": 0, "defaulted": ["name set"],
            "coupling": {"ahp": {"dimension_weights": {"timing": 0.5, "precision": 0.5},
                                 "state_severity": [0.1, 0.2, 0.3, 0.4],
                                 "consistency_ratio": {"dimensions": 0.0, "states": 0.0}},
                         "units": []}}
XFMV = b'<?xml version="1.0"?><FM><Functions><Function><IDNr>0</IDNr><IDName>A</IDName></Function></Functions></FM>'


class Recorder:
    """A MockTransport handler that records requests and answers with a fixed response."""

    def __init__(self, status: int, body: object, content_type: str = "application/json") -> None:
        self.requests: list[httpx.Request] = []
        self.status, self.body, self.content_type = status, body, content_type

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.requests.append(request)
        content = self.body if isinstance(self.body, bytes) else json.dumps(self.body).encode()
        return httpx.Response(self.status, content=content, headers={"Content-Type": self.content_type})


def _run(argv: list[str], handler: Recorder) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(argv, transport=httpx.MockTransport(handler), stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture
def xfmv_file(tmp_path: Path) -> Path:
    path = tmp_path / "model.xfmv"
    path.write_bytes(XFMV)
    return path


def test_import_posts_raw_xml_with_the_key(xfmv_file: Path) -> None:
    handler = Recorder(201, IMPORTED)
    code, out, err = _run(["import-xfmv", str(xfmv_file), "--url", "http://svc:8000", "--key", "k1"], handler)
    assert (code, err) == (0, "")
    assert json.loads(out) == IMPORTED
    (req,) = handler.requests
    assert (req.method, str(req.url)) == ("POST", "http://svc:8000/v1/systems/import")
    assert req.headers["content-type"] == "application/xml"
    assert req.headers["authorization"] == "Bearer k1"
    assert req.content == XFMV


def test_import_with_options_sends_multipart(xfmv_file: Path, tmp_path: Path) -> None:
    options = tmp_path / "options.json"
    options.write_text(json.dumps({"name": "Pumps", "components": {"f0": {"component": "pump-1"}}}))
    handler = Recorder(201, IMPORTED)
    code, _, _ = _run(["import-xfmv", str(xfmv_file), "--key", "k", "--options", str(options)], handler)
    assert code == 0
    (req,) = handler.requests
    assert req.headers["content-type"].startswith("multipart/form-data; boundary=")
    body = req.content
    assert b'name="file"; filename="model.xfmv"' in body and XFMV in body
    assert b'name="options"' in body
    assert b'{"name": "Pumps", "components": {"f0": {"component": "pump-1"}}}' in body


def test_import_error_prints_problem_detail_and_exits_3(xfmv_file: Path) -> None:
    problem = {"type": "about:blank", "title": "Unprocessable Content", "status": 422,
               "detail": "the .xfmv file is not valid",
               "errors": [{"loc": ["body", "xfmv"], "msg": "malformed XML at line 3, column 26: mismatched tag"}]}
    handler = Recorder(422, problem, "application/problem+json")
    code, out, err = _run(["import-xfmv", str(xfmv_file), "--key", "k"], handler)
    assert (code, out) == (3, "")
    assert "HTTP 422: Unprocessable Content" in err
    assert "the .xfmv file is not valid" in err
    assert "body.xfmv: malformed XML at line 3, column 26" in err


def test_import_rejects_bad_options_locally(xfmv_file: Path, tmp_path: Path) -> None:
    options = tmp_path / "options.json"
    options.write_text("{not json")
    handler = Recorder(201, {})
    code, _, err = _run(["import-xfmv", str(xfmv_file), "--options", str(options)], handler)
    assert code == 2 and "is not valid JSON" in err
    assert handler.requests == []


def test_missing_file_exits_2(tmp_path: Path) -> None:
    handler = Recorder(201, {})
    code, _, err = _run(["import-xfmv", str(tmp_path / "absent.xfmv")], handler)
    assert code == 2 and "cannot read" in err and handler.requests == []


def test_export_writes_the_file(tmp_path: Path) -> None:
    handler = Recorder(200, XFMV, "application/xml")
    target = tmp_path / "out.xfmv"
    code, out, _ = _run(["export-xfmv", "sys-9", "--url", "http://svc", "--key", "k", "-o", str(target)], handler)
    assert code == 0 and target.read_bytes() == XFMV
    assert f"wrote {len(XFMV)} bytes" in out
    (req,) = handler.requests
    assert (req.method, req.url.path, dict(req.url.params)) == ("GET", "/v1/systems/sys-9/export", {"format": "xfmv"})
    assert req.headers["authorization"] == "Bearer k"


def test_export_not_found_exits_3(tmp_path: Path) -> None:
    handler = Recorder(404, {"title": "Not Found", "status": 404, "detail": "no system sys-0"},
                       "application/problem+json")
    target = tmp_path / "out.xfmv"
    code, _, err = _run(["export-xfmv", "sys-0", "-o", str(target)], handler)
    assert code == 3 and "no system sys-0" in err and not target.exists()


def test_connection_failure_exits_4(xfmv_file: Path) -> None:
    def refuse(request: httpx.Request) -> httpx.Response:
        raise httpx.ConnectError("connection refused", request=request)

    out, err = io.StringIO(), io.StringIO()
    code = main(["import-xfmv", str(xfmv_file), "--retries", "0"], transport=httpx.MockTransport(refuse),
                stdout=out, stderr=err)
    assert code == 4 and "connection refused" in err.getvalue()


def test_help_lists_the_subcommands(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for command in ("serve", "systems", "assets", "measurements", "fleets", "rul", "replay", "openapi",
                    "import-xfmv", "export-xfmv"):
        assert command in text


def test_no_key_sends_no_authorization(xfmv_file: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("RESONANCE_API_KEY", raising=False)
    handler = Recorder(201, IMPORTED)
    code, _, _ = _run(["import-xfmv", str(xfmv_file)], handler)
    assert code == 0 and "authorization" not in handler.requests[0].headers


def test_a_server_error_exits_4(xfmv_file: Path) -> None:
    handler = Recorder(500, {"title": "Internal Server Error", "status": 500, "detail": "boom"},
                       "application/problem+json")
    code, _, err = _run(["import-xfmv", str(xfmv_file)], handler)
    assert code == 4 and "boom" in err
    assert len(handler.requests) == 1  # an import is not retried


def test_a_503_on_a_read_is_retried_then_answered(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("app.client._core.RetryPolicy.delay", lambda self, attempt, response=None: 0.0)
    answers = [httpx.Response(503, json={"title": "Service Unavailable", "status": 503, "detail": "busy"}),
               httpx.Response(200, json={"items": [], "total": 0})]
    seen: list[httpx.Request] = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        return answers.pop(0)

    out, err = io.StringIO(), io.StringIO()
    code = main(["assets", "list", "--json"], transport=httpx.MockTransport(handler), stdout=out, stderr=err)
    assert (code, json.loads(out.getvalue())) == (0, {"items": [], "total": 0})
    assert len(seen) == 2


def test_usage_errors_exit_2(tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["assets", "frobnicate"])
    assert exc.value.code == 2
    bad = tmp_path / "bad.csv"
    bad.write_text("component,cycles\nc1,10\n")
    handler = Recorder(200, {})
    code, _, err = _run(["measurements", "push", "A", str(bad)], handler)
    assert code == 2 and "missing: value" in err and handler.requests == []


def test_url_and_key_come_from_the_environment_and_options_win(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RESONANCE_URL", "http://env-host:9000")
    monkeypatch.setenv("RESONANCE_API_KEY", "env-key")
    handler = Recorder(200, {"items": [], "total": 0})
    assert _run(["systems", "list", "--json"], handler)[0] == 0
    assert _run(["--url", "http://opt-host:1", "systems", "list", "--key", "opt-key"], handler)[0] == 0
    first, second = handler.requests
    assert (first.url.host, first.url.port, first.headers["authorization"]) == ("env-host", 9000, "Bearer env-key")
    assert (second.url.host, second.url.port, second.headers["authorization"]) == ("opt-host", 1, "Bearer opt-key")


# --- fleets ------------------------------------------------------------------------------------

def _fit_body(status: str = "succeeded", coverage: float = 0.9, **extra: object) -> dict:
    """A fleet fit as the service answers it (app.schemas.fleets.FleetFitPublic)."""
    body: dict = {"id": "fit-1", "fleet": "rotors", "status": status, "created_at": "2026-12-01T10:00:00Z",
                  "settings": {}, "members": [], "n_components": 5, "n_measurements": 100,
                  "coverage_warn_below": 0.8}
    if status == "succeeded":
        body |= {"finished_at": "2026-12-01T10:00:08Z", "mean": [-9.9, 3.8],
                 "cov": [[0.04, -0.018], [-0.018, 0.01]], "population_cov": [[0.03, -0.015], [-0.015, 0.008]],
                 "excluded": [{"key": "a1/c9", "reason": "4 measurements (at least 5 needed)"}],
                 "noise": {"measurement_noise_m": 1e-4, "process_noise": 0.02, "reference_cycles": 1000.0,
                           "disturbance_scale": 0.0, "disturbance_memory_cycles": None},
                 "scores": [{"stage": f, "members": 5, "median_relative_error": 0.05, "coverage_90": coverage,
                             "median_relative_width": 0.3, "mean_relative_interval_score": 0.4}
                            for f in (0.25, 0.5, 0.75)]}
    return body | extra


class Answers:
    """A MockTransport handler answering the requests in turn with the given (status, body)."""

    def __init__(self, *answers: tuple[int, object]) -> None:
        self.answers, self.requests = list(answers), []

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.requests.append(request)
        status, body = self.answers.pop(0)
        kind = "application/problem+json" if status >= 400 else "application/json"
        return httpx.Response(status, json=body, headers={"Content-Type": kind})


def _run_with(argv: list[str], handler: Answers) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = main(argv, transport=httpx.MockTransport(handler), stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def test_fleets_fit_shows_the_prior_with_its_sd_and_correlation() -> None:
    handler = Answers((201, _fit_body()))
    code, out, err = _run_with(["fleets", "fit", "rotors"], handler)
    assert (code, err) == (0, "")
    (req,) = handler.requests
    assert (req.method, req.url.path, req.content) == ("POST", "/v1/fleets/rotors/prior", b"")
    assert "wait" not in req.url.params
    row = next(line for line in out.splitlines() if "log10 C" in line and "-9.9" in line)
    # the predictive cov's sd √0.04 and correlation −0.018 / (0.2 · 0.1), not the population cov's (−0.968)
    assert [c.strip() for c in row.strip("│ ").split("│")] == ["log10 C", "-9.9", "0.2", "-0.9"]
    assert "left out a1/c9: 4 measurements" in out and "warning" not in out


def test_fleets_fit_follows_a_background_fit_until_it_ends(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("app.client.sync.time.sleep", lambda s: None)
    handler = Answers((202, _fit_body("running")), (200, _fit_body("running")), (200, _fit_body()))
    code, out, err = _run_with(["fleets", "fit", "rotors"], handler)
    assert code == 0 and "runs in the background" in err
    assert [r.url.path for r in handler.requests[1:]] == ["/v1/fleets/rotors/prior/fits/fit-1"] * 2
    assert out.startswith("fleet rotors: fit fit-1, 5 components, 100 measurements")


def test_a_failed_background_fit_exits_3_with_its_reason(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("app.client.sync.time.sleep", lambda s: None)
    failed = _fit_body("failed", error="the fleet has 2 usable component(s), at least 3 are needed")
    code, out, err = _run_with(["fleets", "fit", "rotors"], Answers((202, _fit_body("running")), (200, failed)))
    assert code == 3 and out == ""
    assert "fit fit-1 of fleet rotors failed: the fleet has 2 usable component(s)" in err


def test_fleets_fit_no_wait_prints_the_running_fit_id() -> None:
    handler = Answers((202, _fit_body("running")))
    code, out, _ = _run_with(["fleets", "fit", "rotors", "--no-wait"], handler)
    assert (code, out) == (0, "fit-1\n")
    assert handler.requests[0].url.params["wait"] == "false"


def test_fleets_fit_sends_its_settings_and_refuses_a_non_object(tmp_path: Path) -> None:
    settings = tmp_path / "settings.json"
    settings.write_text(json.dumps({"tune_noise": False}))
    handler = Answers((201, _fit_body()))
    assert _run_with(["fleets", "fit", "rotors", "--settings", str(settings), "--json"], handler)[0] == 0
    assert json.loads(handler.requests[0].content) == {"tune_noise": False}
    settings.write_text("[1, 2]")
    code, _, err = _run_with(["fleets", "fit", "rotors", "--settings", str(settings)], Answers())
    assert code == 2 and "must hold a JSON object" in err


def test_fleets_show_warns_exactly_when_the_check_under_covers() -> None:
    code, out, _ = _run_with(["fleets", "show", "rotors"], Answers((200, _fit_body(coverage=0.79))))
    assert code == 0 and "warning: the 90 % intervals covered fewer than 80 %" in out
    assert "at 25 %, 50 %, 75 % of life" in out
    code, out, _ = _run_with(["fleets", "show", "rotors"], Answers((200, _fit_body(coverage=0.8))))
    assert code == 0 and "warning" not in out
    # the threshold is the service's answer, not a constant of the client
    code, out, _ = _run_with(["fleets", "show", "rotors"],
                             Answers((200, _fit_body(coverage=0.8, coverage_warn_below=0.85))))
    assert code == 0 and "warning: the 90 % intervals covered fewer than 85 %" in out
    code, out, _ = _run_with(["fleets", "show", "rotors"],
                             Answers((200, _fit_body(coverage=0.79, coverage_warn_below=0.7))))
    assert code == 0 and "warning" not in out


def test_fleets_show_without_a_fit_exits_3() -> None:
    problem = {"type": "about:blank", "title": "Not Found", "status": 404,
               "detail": "fleet 'rotors' has no succeeded prior fit"}
    code, out, err = _run_with(["fleets", "show", "rotors"], Answers((404, problem)))
    assert (code, out) == (3, "") and "no succeeded prior fit" in err


def test_fleets_list_shows_the_latest_fit() -> None:
    page = {"items": [{"name": "rotors", "n_assets": 3, "n_components": 6, "n_measurements": 120,
                       "latest_fit": {"id": "fit-1", "finished_at": "2026-12-01T10:00:08Z"}},
                      {"name": "new", "n_assets": 1, "n_components": 1, "n_measurements": 0, "latest_fit": None}],
            "total": 2}
    code, out, _ = _run_with(["fleets", "list", "--limit", "5"], Answers((200, page)))
    assert code == 0 and "fleets (2 of 2)" in out
    assert any("rotors" in line and "fit-1" in line and "2026-12-01T10:00:08" in line for line in out.splitlines())


def test_fleets_show_gives_the_levels_of_a_method_without_a_disturbance_only_when_one_is_kept() -> None:
    plain = {"measurement_noise_m": 1e-4, "process_noise": 0.1375}
    kept = _fit_body()
    kept["noise"] |= {"disturbance_scale": 0.2, "disturbance_memory_cycles": 11300.0, "without_disturbance": plain,
                      "disturbance": {"supported": True, "fitted_scale": 0.2, "fitted_memory_cycles": 11300.0,
                                      "log_likelihood_gain": 1820.0, "parameters": 2, "criterion": "AIC"}}
    code, out, _ = _run_with(["fleets", "show", "rotors"], Answers((200, kept)))
    assert code == 0 and "yes: log-likelihood gain 1,820 for 2 parameters" in out
    assert any("without a disturbance: σ_w" in line and "0.1375" in line for line in out.splitlines())
    dropped = _fit_body()
    dropped["noise"] |= {"without_disturbance": plain}
    code, out, _ = _run_with(["fleets", "show", "rotors"], Answers((200, dropped)))
    assert code == 0 and "without a disturbance" not in out


# --- rough edges: URLs, unreachable services, closed pipes, hints, labels ------------------------

def _no_wait(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("app.client.RetryPolicy.delay", lambda self, attempt, response=None: 0.0)


def test_a_url_without_a_scheme_is_taken_as_http(capsys: pytest.CaptureFixture[str]) -> None:
    handler = Recorder(200, {"items": [], "total": 0})
    code, _, err = _run(["--url", "localhost:8871", "systems", "list"], handler)
    assert (code, err) == (0, "")
    assert str(handler.requests[0].url) == "http://localhost:8871/v1/systems?limit=50&offset=0"
    with pytest.raises(SystemExit):
        main(["systems", "list", "--help"])
    assert "http:// is assumed" in " ".join(capsys.readouterr().out.split())


def test_a_url_of_another_scheme_is_a_usage_error_with_a_hint() -> None:
    handler = Recorder(200, {"items": [], "total": 0})
    code, _, err = _run(["--url", "ftp://svc:8871", "systems", "list"], handler)
    assert code == 2 and "unsupported URL scheme 'ftp'" in err and "http://" in err
    assert handler.requests == []


def _refusing(calls: list[httpx.Request]):
    def refuse(request: httpx.Request) -> httpx.Response:
        calls.append(request)
        raise httpx.ConnectError("[Errno 111] Connection refused", request=request)
    return refuse


def test_a_service_that_refuses_the_first_connection_fails_at_once_with_a_hint() -> None:
    calls: list[httpx.Request] = []
    out, err = io.StringIO(), io.StringIO()
    code = main(["assets", "list", "--url", "http://127.0.0.1:9"], transport=httpx.MockTransport(_refusing(calls)),
                stdout=out, stderr=err)
    assert code == 4 and len(calls) == 1
    lines = err.getvalue().splitlines()
    assert "Connection refused" in lines[0] and "retry" not in err.getvalue()
    assert lines[1] == ("hint: is the service running at http://127.0.0.1:9? Set --url or RESONANCE_URL; "
                        "--retries N waits for a service that is starting")


def test_retries_given_wait_for_a_starting_service_with_one_notice_per_retry(monkeypatch: pytest.MonkeyPatch) -> None:
    _no_wait(monkeypatch)
    calls: list[httpx.Request] = []
    out, err = io.StringIO(), io.StringIO()
    code = main(["assets", "list", "--retries", "2"], transport=httpx.MockTransport(_refusing(calls)),
                stdout=out, stderr=err)
    assert code == 4 and len(calls) == 3
    notices = [line for line in err.getvalue().splitlines() if line.startswith("resonance: GET /v1/assets")]
    assert len(notices) == 2
    assert "Connection refused; retry 1 of 2 in 0.0 s" in notices[0] and "retry 2 of 2" in notices[1]


def test_a_restart_during_a_command_is_retried_with_a_notice(monkeypatch: pytest.MonkeyPatch) -> None:
    """Once the service has answered, a refused connection is a restart: waited out, and said so."""
    _no_wait(monkeypatch)
    page = {"items": [], "total": 30}
    steps: list[object] = [page, httpx.ConnectError, page]
    seen: list[httpx.Request] = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request)
        step = steps.pop(0)
        if step is httpx.ConnectError:
            raise httpx.ConnectError("[Errno 111] Connection refused", request=request)
        return httpx.Response(200, json=step)

    out, err = io.StringIO(), io.StringIO()
    code = main(["history", "A", "--last", "5"], transport=httpx.MockTransport(handler), stdout=out, stderr=err)
    assert code == 0 and len(seen) == 3
    assert err.getvalue().splitlines() == [
        "resonance: GET /v1/assets/A/history: [Errno 111] Connection refused; retry 1 of 5 in 0.0 s"]
    assert seen[-1].url.params["offset"] == "25" and seen[-1].url.params["limit"] == "5"


def test_a_503_is_retried_with_a_notice(monkeypatch: pytest.MonkeyPatch) -> None:
    _no_wait(monkeypatch)
    handler = Answers((503, {"title": "Service Unavailable", "status": 503, "detail": "database unavailable"}),
                      (200, {"items": [], "total": 0}))
    code, _, err = _run_with(["fleets", "list"], handler)
    assert code == 0 and err == "resonance: GET /v1/fleets: HTTP 503; retry 1 of 5 in 0.0 s\n"


def _rul_body(censored: float, horizon: float | None, points: int = 3) -> dict:
    block = {"cycles_now": 1000.0, "rul_cycles": {"mean": 4200.0, "median": 5100.0, "sd": 900.0,
                                                  "quantiles": {"0.05": 3000.0, "0.5": 5100.0, "0.95": None}},
             "censored_fraction": censored,
             "eol_cycles": {"mean": 5200.0, "median": 6100.0, "sd": 900.0, "quantiles": {}},
             "failure_probability": {"horizon_cycles": horizon, "p": 1.0 - censored},
             "reliability": [{"cycles": 10.0 * k, "r": 1.0 - k / points} for k in range(points)],
             "histogram": {"edges": [0.0, 1.0], "counts": [1.0]}}
    return {"asset_id": "A", "components": [{**block, "id": "c1"}], "system": block}


class Broken(io.StringIO):
    """A standard output whose reader went away."""

    def write(self, text: str) -> int:
        raise BrokenPipeError(32, "Broken pipe")


def test_a_closed_standard_output_ends_the_command_quietly() -> None:
    handler = Answers((200, _rul_body(0.0, None)))
    err = io.StringIO()
    code = main(["rul", "A", "--json"], transport=httpx.MockTransport(handler), stdout=Broken(), stderr=err)
    assert (code, err.getvalue()) == (141, "")


def test_rul_json_into_a_closed_pipe_prints_no_traceback() -> None:
    """As `resonance rul --json | head` with a reader gone before the output is written: the real
    standard output, in a process of its own (the answer is large enough to fill any pipe)."""
    import subprocess
    import sys

    script = ("import sys, httpx\nfrom app.cli import main\nfrom tests.test_cli import _rul_body\n"
              "answer = _rul_body(0.1, 5000.0, points=4000)\n"
              "handler = lambda request: httpx.Response(200, json=answer)\n"
              "sys.exit(main(['rul', 'A', '--json'], transport=httpx.MockTransport(handler)))\n")
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            cwd=Path(__file__).resolve().parents[1])
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader is gone before anything is written
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141, stderr
    assert "Traceback" not in stderr and "BrokenPipeError" not in stderr and stderr == ""


def test_measurements_push_help_lists_the_csv_columns(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["measurements", "push", "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for column in ("component", "cycles", "value", "sigma_m", "id", "timestamp"):
        assert any(line.strip().startswith(column + " ") for line in text.splitlines()), column
    assert "component,cycles,value" in text and "the crack length in metres" in text


UNAUTHORISED = {"type": "about:blank", "title": "Unauthorized", "status": 401, "detail": "a valid API key is required"}


def test_a_401_hints_at_the_key(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("RESONANCE_API_KEY", raising=False)
    code, _, err = _run_with(["assets", "list"], Answers((401, UNAUTHORISED)))
    assert code == 3 and "HTTP 401: Unauthorized" in err
    assert err.splitlines()[-1] == "hint: the service needs an API key: pass --key KEY or set RESONANCE_API_KEY"
    code, _, err = _run_with(["assets", "list", "--key", "wrong"], Answers((401, UNAUTHORISED)))
    assert err.splitlines()[-1] == "hint: the service did not accept the API key from --key; check it"
    monkeypatch.setenv("RESONANCE_API_KEY", "stale")
    code, _, err = _run_with(["assets", "list"], Answers((401, UNAUTHORISED)))
    assert err.splitlines()[-1] == "hint: the service did not accept the API key from RESONANCE_API_KEY; check it"
    code, _, err = _run_with(["assets", "list"], Answers((404, {"title": "Not Found", "status": 404, "detail": "x"})))
    assert "hint" not in err


def test_rul_labels_a_mean_over_the_failing_lives_only() -> None:
    code, out, _ = _run_with(["rul", "A", "--mode", "stochastic", "--horizon", "5000"],
                             Answers((200, _rul_body(0.25, 5000.0))))
    assert code == 0
    header = next(line for line in out.splitlines() if "RUL median" in line)
    assert "RUL mean¹" in header and "P(fail ≤ 5,000)" in header
    assert ("¹ mean of the lives that end within 5,000 cycles only (the censored fraction is left out); "
            "the median and quantiles are over every life") in out
    code, out, _ = _run_with(["rul", "A"], Answers((200, _rul_body(0.0, None))))
    assert code == 0 and "¹" not in out and "RUL mean" in out


# --- systems revise, revisions and --revision (SPEC §8.1) -------------------------------------

def _revised_answer() -> dict:
    """A PUT's answer for the steam turbine without f5's Resource label, its changes from the diff itself."""
    from app.fram.analysis import analyse
    from app.fram.definition import SystemDefinition
    from app.fram.revision_diff import RevisionState, revision_changes
    from tests.factories import steam_turbine

    before, after = steam_turbine(), steam_turbine()
    next(u for u in after["units"] if u["id"] == "f5")["resource"] = []
    states = [RevisionState(d, analyse(d)) for d in map(SystemDefinition.model_validate, (before, after))]
    coupling = {k: v for k, v in states[1].coupling.items() if k != "centrality"}
    return {"id": "sys-1", "name": "steam-turbine", "revision": 2, "units": 13, "couplings": 28, "coupling": coupling,
            "changes": revision_changes(*states), "reidentified": [
                {"asset_id": "a1", "component": "shaft", "unit_id": "f5", "n_particles": {"before": 400, "after": 360},
                 "disturbance_scale": {"before": 0.1, "after": 0.08}, "kept": False, "unit_removed": False}]}


def test_systems_revise_puts_a_json_definition_and_prints_the_changes(tmp_path: Path) -> None:
    definition = tmp_path / "turbine.json"
    definition.write_text(json.dumps({"name": "steam-turbine", "units": [{"id": "f1", "name": "A"}]}))
    handler = Recorder(200, _revised_answer())
    code, out, err = _run(["systems", "revise", "sys-1", str(definition)], handler)
    assert (code, err) == (0, "")
    (req,) = handler.requests
    assert (req.method, req.url.path) == ("PUT", "/v1/systems/sys-1")
    assert json.loads(req.content) == {"name": "steam-turbine", "units": [{"id": "f1", "name": "A"}]}
    lines = out.splitlines()
    assert lines[0] == "system sys-1 (steam-turbine) is at revision 2: 13 units, 28 couplings"
    assert lines[1] == "changes: 1 unit edited, 1 coupling removed"
    assert "  units edited: f5 (resource)" in lines
    assert "  coupling removed: f13 -> f5 (bearing oil film: resource)" in lines
    f5 = next(line for line in lines if line.lstrip("│ ").startswith("f5 "))
    assert "edited" in f5 and "-0.006869" in f5
    f1 = next(line for line in lines if line.lstrip("│ ").startswith("f1 ")).split("│")
    assert [cell.strip() for cell in f1[1:6]] == ["f1", "unchanged", "0.02505", "0.02505", "0"]  # its loss holds
    assert "components re-identified" in out and "400 -> 360" in out

    code, out, _ = _run(["systems", "revise", "sys-1", str(definition), "--json"], Recorder(200, _revised_answer()))
    assert code == 0 and json.loads(out)["changes"]["summary"] == "1 unit edited, 1 coupling removed"


def test_systems_revise_sends_an_xfmv_file_as_the_import_with_system_id(xfmv_file: Path, tmp_path: Path) -> None:
    handler = Recorder(200, {**_revised_answer(), "defaulted": ["name set"]})
    code, out, _ = _run(["systems", "revise", "sys-1", str(xfmv_file)], handler)
    assert code == 0
    (req,) = handler.requests
    assert (req.method, req.url.path, dict(req.url.params)) == ("POST", "/v1/systems/import", {"system_id": "sys-1"})
    assert req.headers["content-type"] == "application/xml" and req.content == XFMV
    assert "  defaulted: name set" in out.splitlines()
    options = tmp_path / "options.json"
    options.write_text("[1]")
    code, _, err = _run(["systems", "revise", "sys-1", str(xfmv_file), "--options", str(options)], handler)
    assert code == 2 and "must hold a JSON object" in err and len(handler.requests) == 1


def test_systems_revisions_lists_them_newest_first() -> None:
    changes = _revised_answer()["changes"]
    page = {"total": 2, "items": [
        {"revision": 2, "created_at": "2026-12-26T10:00:00Z", "units": 13, "couplings": 28,
         "summary": changes["summary"], "changes": changes},
        {"revision": 1, "created_at": "2026-12-25T10:00:00Z", "units": 13, "couplings": 29,
         "summary": "initial revision", "changes": None}]}
    handler = Recorder(200, page)
    code, out, _ = _run(["systems", "revisions", "sys-1", "--limit", "5"], handler)
    assert code == 0
    (req,) = handler.requests
    assert (req.url.path, dict(req.url.params)) == ("/v1/systems/sys-1/revisions", {"limit": "5", "offset": "0"})
    assert "revisions of sys-1 (2 of 2, newest first)" in out
    assert "1 unit edited, 1 coupling removed" in out and "initial revision" in out


def test_revision_reads_send_the_revision(tmp_path: Path) -> None:
    answer = _revised_answer()
    system = {"id": "sys-1", "name": "steam-turbine", "units": 13, "couplings": 29, "revision": 1,
              "created_at": "2026-12-25T10:00:00Z", "coupling": answer["coupling"], "definition": {}}
    handler = Recorder(200, system)
    code, out, _ = _run(["systems", "show", "sys-1", "--revision", "1"], handler)
    assert code == 0 and out.splitlines()[0] == "steam-turbine  (sys-1, revision 1)"
    handler = Recorder(200, answer["coupling"])
    assert _run(["systems", "coupling", "sys-1", "--revision", "1"], handler)[0] == 0
    export = Recorder(200, XFMV, "application/xml")
    assert _run(["systems", "export", "sys-1", "--revision", "3", "-o", str(tmp_path / "r3.xfmv")], export)[0] == 0
    assert [dict(r.url.params) for r in (*handler.requests, *export.requests)] == [
        {"revision": "1"}, {"format": "xfmv", "revision": "3"}]
    show = Recorder(200, system)
    assert _run(["systems", "show", "sys-1"], show)[0] == 0 and dict(show.requests[0].url.params) == {}
    code, _, err = _run(["systems", "show", "sys-1", "--revision", "0"], show)
    assert code == 2 and "--revision must be 1 or more" in err and len(show.requests) == 1
