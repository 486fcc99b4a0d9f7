"""Metrics across worker processes (prometheus-client multi-process mode)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

from app.observability import MULTIPROCESS_ENV

REPO = Path(__file__).resolve().parents[1]


def _python(code: str, metrics_dir: Path) -> str:
    env = {**os.environ, MULTIPROCESS_ENV: str(metrics_dir)}
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True,
                          check=True, timeout=60)
    return done.stdout


def _sample(text: str, name: str) -> float:
    values = [line.split()[-1] for line in text.splitlines() if line.split(" ")[0] == name]
    assert len(values) == 1, f"{name} appears {len(values)} times in\n{text}"
    return float(values[0])


def test_metrics_sum_the_counters_of_every_process(tmp_path: Path):
    for applied, seconds in ((3, 0.002), (4, 0.03)):
        _python("from app.observability import ESTIMATOR_UPDATE_SECONDS as h, MEASUREMENTS_APPLIED as m\n"
                f"m.inc({applied}); h.observe({seconds})", tmp_path)
    text = _python("import sys\nfrom app.observability import ACTIVE_ASSETS, metrics_text\n"
                   "ACTIVE_ASSETS.count = lambda: 5.0\nsys.stdout.write(metrics_text().decode())", tmp_path)
    assert _sample(text, "resonance_measurements_applied_total") == 7
    assert _sample(text, "resonance_estimator_update_seconds_count") == 2
    assert abs(_sample(text, "resonance_estimator_update_seconds_sum") - 0.032) < 1e-12
    assert _sample(text, 'resonance_estimator_update_seconds_bucket{le="0.0025"}') == 1
    assert _sample(text, "resonance_active_assets") == 5


def test_the_stored_assets_gauge_is_nan_until_the_application_sets_its_count(tmp_path: Path):
    text = _python("import sys\nfrom app.observability import metrics_text\n"
                   "sys.stdout.write(metrics_text().decode())", tmp_path)
    assert math.isnan(_sample(text, "resonance_active_assets"))
