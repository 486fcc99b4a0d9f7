"""Smoke tests of the benchmark helpers (bench/): data readers, Paris fits, the ProgPy model.

Fast (< a few seconds); tests that need ../shared/data or progpy skip with the reason.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.estimation.config import ModelConfig
from app.estimation.paris import ParisModel
from bench import common, datasets
from bench.progpy_model import plate_increment, systematic_resample

needs_virkler = pytest.mark.skipif(not datasets.VIRKLER_CSV.is_file(),
                                   reason=f"Virkler data absent ({datasets.VIRKLER_CSV})")
needs_lu_meeker = pytest.mark.skipif(not datasets.LU_MEEKER_CSV.is_file(),
                                     reason=f"Lu–Meeker data absent ({datasets.LU_MEEKER_CSV})")


@needs_virkler
def test_virkler_loader_parses_68_panels_of_164_levels():
    specs = datasets.virkler()
    assert len(specs) == 68
    for s in specs:
        assert s.cycles.size == 164 and s.cycles[0] == 0
        assert s.crack_m[0] == pytest.approx(0.009) and s.crack_m[-1] == pytest.approx(0.0498)
        assert np.all(np.diff(s.cycles) > 0) and np.all(np.diff(s.crack_m) > 0)


@needs_virkler
def test_virkler_fits_match_the_published_constants():
    # data/README: m ≈ 2.87 ± 0.16, median C ≈ 8.6e-11 with the secant ΔK of the mt panel.
    fits = np.array([datasets.paris_fit(s, datasets.VIRKLER_MODEL) for s in datasets.virkler()])
    assert fits[:, 1].mean() == pytest.approx(2.87, abs=0.02)
    assert fits[:, 1].std() == pytest.approx(0.16, abs=0.02)
    assert np.median(10 ** fits[:, 0]) == pytest.approx(8.6e-11, rel=0.05)


@needs_lu_meeker
def test_lu_meeker_loader_converts_inches():
    specs = datasets.lu_meeker()
    assert len(specs) == 21
    assert all(s.crack_m[0] == pytest.approx(0.9 * 0.0254) for s in specs)


def test_paris_fit_recovers_constants_of_a_closed_form_path():
    # Infinite plate, a(N) from the closed form; the secant fit on a fine grid must return C and m.
    log10_c, m, ds = -10.0, 3.2, 100.0
    k = 1 - m / 2
    n = np.linspace(0, 0.9 * (-(0.01 ** k)) / (k * 10 ** log10_c * (ds * math.sqrt(math.pi)) ** m), 400)
    a = (0.01 ** k + k * 10 ** log10_c * (ds * math.sqrt(math.pi)) ** m * n) ** (1 / k)
    model = {"geometry": {"type": "infinite_plate"}, "load": {"delta_sigma_mpa": ds}, "critical_crack_m": 1.0}
    fit = datasets.paris_fit(datasets.Specimen("1", n, a), model)
    assert fit[0] == pytest.approx(log10_c, abs=0.02) and fit[1] == pytest.approx(m, abs=0.01)


def test_loo_priors_leave_the_specimen_out():
    fits = [(-10.0, 3.0), (-11.0, 2.0), (-12.0, 4.0)]
    p = datasets.loo_priors(fits)[0]
    assert p["log10_c"]["mean"] == pytest.approx(-11.5) and p["m"]["mean"] == pytest.approx(3.0)
    assert p["log10_c"]["sd"] == pytest.approx(math.sqrt(0.5)) and p["m"]["sd"] == pytest.approx(math.sqrt(2.0))


def test_crossing_cycles_interpolates_linearly():
    s = datasets.Specimen("1", np.array([0.0, 100.0, 200.0]), np.array([1.0, 2.0, 4.0]))
    assert datasets.crossing_cycles(s, 3.0) == pytest.approx(150.0)
    assert datasets.crossing_cycles(s, 5.0) is None


def test_plate_increment_matches_our_growth_on_one_step():
    cfg = ModelConfig.model_validate(common.plate_model())
    ours = ParisModel(cfg)
    a = np.array([0.01, 0.02, 0.03])
    lc, m = np.array([-9.8, -9.9, -10.0]), np.array([3.8, 3.9, 4.0])
    expected = ours.deterministic_growth(a, lc, m, 0.0, 100.0)
    np.testing.assert_allclose(a + plate_increment(a, lc, m, common.DELTA_SIGMA, 100.0), expected, rtol=1e-6)


def test_progpy_model_next_state_is_the_closed_form_without_noise():
    pytest.importorskip("progpy", reason="progpy not installed (the bench extra)")
    from bench.progpy_model import ParisPlateProgPy

    model = ParisPlateProgPy(increment_noise=0.0)
    x = model.StateContainer({"a": np.array([0.01, 0.02]), "log10_c": np.array([-9.8, -9.8]),
                              "m": np.array([3.8, 3.8])})
    nxt = model.next_state(x, model.InputContainer({}), 100.0)
    k = 1 - 3.8 / 2
    expected = (np.array([0.01, 0.02]) ** k + k * 10 ** -9.8 * (75 * math.sqrt(math.pi)) ** 3.8 * 100) ** (1 / k)
    np.testing.assert_allclose(np.ravel(nxt["a"]), expected, rtol=1e-12)
    assert bool(np.all(model.threshold_met(model.StateContainer({"a": np.array([0.06]), "log10_c": np.array([-10.0]),
                                                                 "m": np.array([4.0])}))["EOL"]))


def test_systematic_resample_copies_are_floor_or_ceil_of_n_w():
    np.random.seed(3)
    w = np.random.random(500)
    w /= w.sum()
    counts = np.bincount(systematic_resample(w), minlength=w.size)
    assert counts.sum() == w.size
    assert np.all(counts >= np.floor(w.size * w) - 1e-9) and np.all(counts <= np.ceil(w.size * w) + 1e-9)


def test_ms_stats_and_table():
    st = common.ms_stats([0.001 * k for k in range(1, 11)])
    assert st["median"] == pytest.approx(5.5) and st["p90"] == pytest.approx(9.1) and st["n"] == 10
    assert common.table(["a", "b"], [["x", 1.5]]).splitlines()[2] == "| x | 1.5 |"


def test_real_data_section_says_plainly_when_data_are_absent(monkeypatch):
    from bench import real_data

    def missing(*_a, **_k):
        raise FileNotFoundError("data file not found: /nowhere/virkler.csv")

    monkeypatch.setattr(real_data.datasets, "virkler", missing)
    sec = real_data.run(quick=True)
    assert "absent" in sec.body.lower() and sec.summary[0].startswith("real data: ABSENT")


@pytest.mark.skipif(not __import__("pathlib").Path("/proc/net/tcp").exists(), reason="needs Linux /proc")
def test_connections_per_worker_counts_the_server_side_sockets_a_process_holds():
    import os
    import socket
    from types import SimpleNamespace

    from bench.service import _connections_per_worker

    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    clients = [socket.create_connection(("127.0.0.1", port)) for _ in range(3)]
    accepted = [server.accept()[0] for _ in range(2)]  # the third waits in the backlog
    stray = socket.create_connection(("127.0.0.1", port))  # not one of "the clients"
    accepted.append(server.accept()[0])
    try:
        srv = SimpleNamespace(port=port, proc=SimpleNamespace(pid=os.getpid()))
        ports = [c.getsockname()[1] for c in clients]
        # this process holds both ends; only the server side of the clients' sockets count
        assert _connections_per_worker(srv, ports) == [3]
        assert _connections_per_worker(srv, ports[:1]) == [1]
        assert _connections_per_worker(srv, []) == []
    finally:
        for sock in [*clients, *accepted, stray, server]:
            sock.close()


def test_the_report_carries_the_load_test_section_over(tmp_path):
    """``make bench`` rewrites docs/benchmarks.md but keeps the section ``make load`` wrote."""
    import datetime as dt

    from bench.common import Section
    from bench.report import write

    info = {"nproc": 2, "cpu": "cpu", "memory": "1 GiB", "load_at_start": "0.0", "python": "3.11",
            "numpy": "2", "platform": "linux"}
    path = tmp_path / "benchmarks.md"
    load = "## Load test (Locust)\n\nFigures of the load run.\n\n| route | req/s |\n|---|---|\n| all | 67 |"
    path.write_text("# old\n\n## 1. Old\n\nold body\n\n" + load + "\n\n## Regression guard\n\nold lines\n")
    write([Section("Engine speed", "new body", ["line"])], info, dt.datetime(2026, 1, 1), "cmd", 60.0, False,
          path=path)
    text = path.read_text()
    assert "new body" in text and "old body" not in text
    assert load in text and text.index(load) < text.index("## Regression guard")
    path.unlink()
    write([Section("Engine speed", "new body", ["line"])], info, dt.datetime(2026, 1, 1), "cmd", 60.0, False,
          path=path)
    assert "Load test" not in path.read_text()


def test_dashboard_rows_give_median_slowest_and_the_verdict_on_the_median():
    from bench import dashboard

    rows = dashboard.summary_rows({"fleet overview": [0.5, 4.0, 0.7], "asset": [2.5, 2.1, 2.2]})
    assert rows[0] == ["fleet overview", 3, "0.70", "4.00", "3.0", "yes"]  # one slow load: the median holds
    assert rows[1] == ["asset", 3, "2.20", "2.50", "2.0", "**no**"]


def test_dashboard_section_says_plainly_when_there_is_no_browser(monkeypatch):
    from bench import dashboard

    monkeypatch.setattr(dashboard, "_browser", lambda: "Chromium or chromedriver is not installed")
    sec = dashboard.run(quick=True)
    assert sec.body.startswith("**Not measured**") and sec.summary == [
        "dashboard: ABSENT (Chromium or chromedriver is not installed)"]


def test_dashboard_pages_wait_for_what_each_page_is_for():
    from bench import dashboard

    got = dashboard.pages("http://h", "s1", "a1", assets=7)
    assert got["fleet overview"] == (
        "http://h/ui/", "document.querySelectorAll('#fleet-table tbody tr[data-asset-id]').length === 7")
    assert dashboard.overview_rows(50, exactly=False).endswith("length >= 50"), "the large plant: its first 50 rows"
    assert dashboard.TARGETS[f"{dashboard.BIG}, first load"] == 1.5
    assert got["system"][0] == "http://h/ui/systems/s1" and "svg.fram" in got["system"][1]
    assert got["asset"][0] == "http://h/ui/assets/a1" and "reliability" in got["asset"][1]


def test_the_default_method_goal_lines_judge_error_coverage_and_interval_score_against_pf():
    """Issue 37's check of the default method without a fleet, on hand-made rows: error and interval score no
    worse than pf's, coverage inside the band; a worse score, an over-covering stage and a worse error miss."""
    from bench.real_data import default_goal_lines

    #          method, kernel, (err, cov) at 25 / 50 / 75 %, cov all, α–λ
    rows = [["pf", "marginal", 0.16, 0.94, 0.075, 0.91, 0.082, 0.68, 0.84, 0.8],
            ["coupling_aware", "marginal", 0.15, 0.96, 0.080, 0.98, 0.066, 0.90, 0.95, 0.8]]
    scores = [["pf", "marginal", 0.80, 0.51, 0.71], ["coupling_aware", "marginal", 0.83, 0.50, 0.47]]
    lines = default_goal_lines(rows, scores)
    assert len(lines) == 9
    verdict = {line.split(": ", 1)[1].split(":")[0]: line.startswith("goal met") for line in lines}
    assert verdict == {"25% of life, median error": True, "25% of life, coverage": True,
                       "25% of life, interval score": False, "50% of life, median error": False,
                       "50% of life, coverage": False, "50% of life, interval score": True,
                       "75% of life, median error": True, "75% of life, coverage": True,
                       "75% of life, interval score": True}
    assert default_goal_lines(rows[:1], scores[:1]) == []  # without the default method there is nothing to judge


def test_dashboard_screenshots_only_says_plainly_when_there_is_no_browser(monkeypatch):
    from bench import dashboard

    monkeypatch.setattr(dashboard, "_browser", lambda: "Chromium or chromedriver is not installed")
    with pytest.raises(SystemExit, match="no screenshots: Chromium or chromedriver is not installed"):
        dashboard.screenshots_only()


def test_seed_mean_rows_average_each_figure_over_the_runs_and_refuse_mismatched_runs():
    from bench.real_data import seed_mean_rows

    one = [["pf", "marginal", 0.10, 0.90], ["coupling_aware", "marginal", 0.20, 1.00]]
    two = [["pf", "marginal", 0.30, 0.80], ["coupling_aware", "marginal", 0.40, 0.90]]
    got = seed_mean_rows([one, two])
    assert [r[:2] for r in got] == [["pf", "marginal"], ["coupling_aware", "marginal"]]
    assert got[0][2:] == pytest.approx([0.20, 0.85]) and got[1][2:] == pytest.approx([0.30, 0.95])
    with pytest.raises(ValueError, match="different configurations"):
        seed_mean_rows([one, list(reversed(two))])


def test_pf_upi_lines_hold_it_within_ten_percent_of_pf_at_each_stage():
    from bench.real_data import pf_upi_lines

    #          method, kernel, (err, cov) at 25 / 50 / 75 %, cov all, α–λ
    rows = [["pf", "marginal", 0.100, 0.9, 0.050, 0.9, 0.080, 0.9, 0.9, 0.8],
            ["pf_upi", "marginal", 0.109, 0.9, 0.056, 0.9, 0.070, 0.9, 0.9, 0.8]]
    lines = pf_upi_lines(rows)
    assert [line.startswith("goal met") for line in lines] == [True, False, True]
    assert "+12%" in lines[1]
    assert pf_upi_lines(rows[:1]) == []
