"""``python -m app.serve``: connections spread over the workers by least connections,
closed connections counted back, a dead worker replaced, SIGTERM stopping everything, and a
stop that open streams and requests that outlast the grace period cannot hold up."""

from __future__ import annotations

import http.client
import json
import os
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest

from app import serve, worker_server
from tests.factories import asset_body, plate_measurements
from tests.processes import Served, ServiceProcess, logged_pid

pytestmark = pytest.mark.skipif(not serve.can_hand_off(), reason="no descriptor passing on this platform")


@pytest.fixture
def served(service_process: Callable[..., ServiceProcess]) -> ServiceProcess:
    srv = service_process(Served, workers=2)
    srv.wait_started(2)
    return srv


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return not (stat.exists() and stat.read_text().rsplit(")", 1)[1].split()[0] == "Z")


def test_connections_opened_together_are_spread_evenly_and_stay_with_their_worker(served: ServiceProcess):
    conns = [served.connect() for _ in range(8)]
    for conn in conns:
        conn.connect()  # all eight open before any request: a burst, as clients starting together
    owners = [served.worker_of(conn) for conn in conns]
    assert sorted(Counter(owners).values()) == [4, 4]
    assert [served.worker_of(conn) for conn in conns] == owners  # keep-alive stays put
    for conn in conns:
        conn.close()


def test_a_closed_connection_frees_its_place_on_its_worker(served: ServiceProcess):
    conns = [served.connect() for _ in range(4)]
    owners = [served.worker_of(conn) for conn in conns]
    assert sorted(Counter(owners).values()) == [2, 2]
    emptied = owners[0]
    for conn, owner in zip(conns, owners, strict=True):
        if owner == emptied:
            conn.close()
    time.sleep(1.0)  # the worker reports its open connections ten times a second
    fresh = [served.connect() for _ in range(2)]
    assert [served.worker_of(conn) for conn in fresh] == [emptied, emptied]
    for conn in conns + fresh:
        conn.close()


def test_a_websocket_is_served_and_counted_on_its_worker(served: ServiceProcess):
    from websockets.sync.client import connect

    setup = served.connect()
    setup.request("POST", "/v1/assets", json.dumps(asset_body()), {"Content-Type": "application/json"})
    created = setup.getresponse()
    asset_id = json.loads(created.read())["id"]
    assert created.status == 201
    setup.close()
    time.sleep(1.0)  # no connection open anywhere
    with connect(f"ws://127.0.0.1:{served.port}/v1/assets/{asset_id}/stream") as sock:
        for m in plate_measurements(3):
            sock.send(json.dumps(m))
            assert json.loads(sock.recv(timeout=30))["applied"] is True
        time.sleep(1.0)  # its worker has reported the upgraded connection as open
        other = served.connect()
        other_worker = served.worker_of(other)
    other.close()
    deadline = time.monotonic() + 10
    socket_worker = None
    while socket_worker is None and time.monotonic() < deadline:
        socket_worker = logged_pid(served.log, f"/v1/assets/{asset_id}/stream")
        time.sleep(0.05)
    assert socket_worker is not None and other_worker != socket_worker


def test_a_worker_that_dies_is_replaced_and_the_service_goes_on(served: ServiceProcess):
    first = [served.connect() for _ in range(2)]
    pids = {served.worker_of(conn) for conn in first}
    assert len(pids) == 2
    victim = min(pids)
    os.kill(victim, signal.SIGKILL)
    served.wait_started(3)  # the replacement's start-up
    later = [served.connect() for _ in range(4)]
    owners = {served.worker_of(conn) for conn in later}
    assert victim not in owners
    assert len(owners) == 2 and (pids - {victim}) < owners
    for conn in first + later:
        conn.close()


def test_sigterm_stops_the_workers_and_the_parent(served: ServiceProcess):
    conns = [served.connect() for _ in range(2)]
    pids = {served.worker_of(conn) for conn in conns}
    for conn in conns:
        conn.close()
    served.proc.send_signal(signal.SIGTERM)  # the parent alone, as a process manager would
    assert served.proc.wait(timeout=30) == 0
    deadline = time.monotonic() + 10
    while any(_alive(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in pids)


def test_workers_stop_when_the_parent_is_killed(served: ServiceProcess):
    conns = [served.connect() for _ in range(2)]
    pids = {served.worker_of(conn) for conn in conns}
    for conn in conns:
        conn.close()
    os.kill(served.proc.pid, signal.SIGKILL)  # no chance to stop them: they see the channel close
    served.proc.wait(timeout=10)
    deadline = time.monotonic() + 30
    while any(_alive(pid) for pid in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in pids)


def test_a_worker_that_cannot_start_stops_the_service(tmp_path: Path):
    srv = Served(tmp_path, workers=2, app="app.no_such_module:app")
    try:
        code = srv.proc.wait(timeout=60)
    finally:
        srv.stop()
    assert code == 3  # uvicorn's start-up failure code
    assert "stopped before it started serving" in srv.log.read_text()


def test_an_address_in_use_is_an_error_not_a_traceback():
    import socket as socket_mod

    with socket_mod.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        assert serve.main(["--port", str(port), "--workers", "2"]) == 1


def test_the_command_line_refuses_fewer_than_one_worker(capsys: pytest.CaptureFixture[str]):
    with pytest.raises(SystemExit) as exc:
        serve.main(["--workers", "0"])
    assert exc.value.code == 2
    assert "--workers must be at least 1" in capsys.readouterr().err


def test_load_counts_connections_sent_but_not_yet_reported():
    left, right = __import__("socket").socketpair()
    try:
        worker = serve._Worker(process=None, channel=left)  # type: ignore[arg-type]
        worker.sent = 5
        right.sendall(serve.REPORT.pack(3, 2))  # received 3 so far, 2 of them still open
        assert worker.read_reports() is True
        assert (worker.received, worker.open, worker.ready) == (3, 2, True)
        assert worker.load == 2 + (5 - 3)
        right.sendall(serve.REPORT.pack(5, 1)[:7])  # half a report: kept until the rest arrives
        assert worker.read_reports() and worker.received == 3
        right.sendall(serve.REPORT.pack(5, 1)[7:])
        assert worker.read_reports() and (worker.received, worker.open) == (5, 1)
        right.close()
        assert worker.read_reports() is False  # end of file: the worker is gone
    finally:
        left.close()


def test_a_worker_reports_connections_it_is_still_adopting_as_open():
    import socket as socket_mod

    import uvicorn

    left, right = socket_mod.socketpair()
    try:
        server = worker_server.HandoffServer(uvicorn.Config("app.main:app"), left)
        server.received, server.adopting = 3, 1  # the third is not yet among the connections
        server.server_state.connections.update({object(), object()})  # type: ignore[arg-type]
        server._report()
        assert serve.REPORT.unpack(right.recv(serve.REPORT.size)) == (3, 3)
        server._report()  # unchanged counts are not sent again
        right.setblocking(False)
        with pytest.raises(BlockingIOError):
            right.recv(1)
    finally:
        left.close()
        right.close()


def test_sigterm_ends_open_streams_at_once_well_within_the_grace_period(tmp_path: Path):
    """An events stream and an NDJSON stream whose client sends nothing more are open; the
    grace period is a minute, and the service is gone long before it."""
    srv = Served(tmp_path, workers=2, options=("--timeout-graceful-shutdown", "60"))
    try:
        srv.wait_started(2)
        setup = srv.connect()
        setup.request("POST", "/v1/assets", json.dumps(asset_body()), {"Content-Type": "application/json"})
        asset_id = json.loads(setup.getresponse().read())["id"]
        setup.close()
        events = srv.connect()
        events.request("GET", f"/ui/assets/{asset_id}/events")
        sse = events.getresponse()
        assert sse.status == 200 and b"event: version" in sse.readline() + sse.readline()
        ingest = srv.connect()
        ingest.putrequest("POST", f"/v1/assets/{asset_id}/measurements")
        ingest.putheader("Content-Type", "application/x-ndjson")
        ingest.putheader("Transfer-Encoding", "chunked")
        ingest.endheaders()
        line = json.dumps(plate_measurements(1)[0]).encode() + b"\n"
        ingest.send(b"%x\r\n%s\r\n" % (len(line), line))  # one line, and the body goes on
        ndjson = ingest.getresponse()
        assert json.loads(ndjson.readline())["applied"] is True
        srv.proc.send_signal(signal.SIGTERM)
        assert srv.proc.wait(timeout=30) == 0  # half the grace period: the streams did not wait for it
        last = json.loads(ndjson.readline())
        assert last["status"] == 503 and "stopping" in last["detail"]
        assert ndjson.read() == b""
        sse.read()  # the events stream ended too (the read returns at its end)
    finally:
        srv.stop()
    assert "did not stop in time" not in srv.log.read_text()


@pytest.mark.parametrize(("workers", "hold"), [(2, "thread"), (2, "loop"), (1, "thread"), (1, "loop")])
def test_a_request_that_outlasts_the_grace_period_does_not_hold_up_the_stop(tmp_path: Path, workers, hold):
    """A request holds its worker for ten minutes (in a thread, or blocking the event loop);
    with a grace period of one second, the stop ends it and the process exits."""
    srv = Served(tmp_path, workers=workers, app="tests.holding_app:app",
                 options=("--timeout-graceful-shutdown", "1"))
    answers: list[object] = []
    try:
        srv.wait_started(workers)

        def held() -> None:
            conn = srv.connect()
            try:
                conn.request("GET", f"/test/hold-{hold}")
                answers.append(conn.getresponse().status)
            except (OSError, http.client.HTTPException) as exc:  # the stop closed the connection
                answers.append(exc)

        client = threading.Thread(target=held, daemon=True)
        client.start()
        deadline = time.monotonic() + 30
        while "holding" not in srv.log.read_text() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert "holding" in srv.log.read_text()
        srv.proc.send_signal(signal.SIGTERM)
        srv.proc.wait(timeout=60)  # ten minutes of work, and the stop is not held up by it
        client.join(timeout=30)
    finally:
        srv.stop()
    log = srv.log.read_text()
    assert "did not stop in time" not in log  # the worker ended itself; the parent did not kill it
    if hold == "loop":  # nothing but the exit deadline could end a blocked event loop
        assert "still running" in log
    if hold == "thread":  # cancelled at the end of the grace period: told to retry, never a 500
        assert answers == [503]
    else:  # the process ended under it
        assert len(answers) == 1 and isinstance(answers[0], (OSError, http.client.HTTPException))


def test_the_command_line_refuses_a_negative_grace_period(capsys: pytest.CaptureFixture[str]):
    with pytest.raises(SystemExit) as exc:
        serve.main(["--timeout-graceful-shutdown", "-1"])
    assert exc.value.code == 2
    assert "--timeout-graceful-shutdown must be at least 0" in capsys.readouterr().err


def test_the_parent_waits_for_a_stopping_worker_past_the_worker_s_own_deadline():
    assert serve.stop_timeout_s(10.0) > 10.0 + serve.EXIT_MARGIN_S
