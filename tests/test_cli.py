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
    for command in ("serve", "systems", "assets", "measurements", "rul", "replay", "openapi",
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
