"""The integration script of docs/client.md runs as written against a live service."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from tests.processes import REPO, LiveServer


def test_the_integration_script_runs(live: LiveServer) -> None:
    text = (REPO / "docs" / "client.md").read_text()
    script = re.search(r"```python\n(.*?)```", text, re.DOTALL).group(1)  # the first Python block
    env = {"RESONANCE_URL": live.url, "PATH": "/usr/bin:/bin"}
    done = subprocess.run(check=False, args=[sys.executable, "-c", script], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == "5 applied, 0 duplicates"
    assert lines[1].startswith("median RUL ")
    assert lines[2].startswith("Conflict - cycles must increase")
    assert lines[3].startswith("refused: impossible - ")


def _walk_through() -> str:
    text = (REPO / "README.md").read_text()
    after = text.split("A complete\nwalk-through", 1)[1]
    return re.search(r"```sh\n(.*?)```", after, re.DOTALL).group(1)


@pytest.mark.slow  # starts the service as a real process
def test_the_readme_walk_through_runs_as_written_and_its_outputs_are_current(tmp_path) -> None:
    """The README's asset walk-through, run by bash against a service holding the example that
    `make run` loads, succeeds step by step, and the outlier refusal it quotes says what the
    service says now (the number of predictive sds, to 2 %: the seed fixes it up to rounding)."""
    import shutil

    if shutil.which("curl") is None:
        pytest.skip("curl is not installed")
    server = LiveServer(tmp_path)
    seeded = subprocess.run([sys.executable, "-m", "app.seed", "examples/steam_turbine.json"], cwd=REPO,
                            env=server.env, capture_output=True, text=True, timeout=120)
    assert seeded.returncode == 0, seeded.stderr
    server.start()
    try:
        script = _walk_through().replace("BASE=http://127.0.0.1:8000", f"BASE={server.url}")
        done = subprocess.run(["bash", "-euo", "pipefail", "-c", script + "\necho; echo \"ASSET=$ASSET\"\n"],
                              cwd=REPO, capture_output=True, text=True, timeout=300)
    finally:
        server.stop()
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert re.search(r"^ASSET=[0-9a-f-]{36}$", done.stdout, re.M), done.stdout[-500:]
    # the two refusals the README shows (millimetres, the outlier), and no other problem
    assert re.findall(r'"status": ?(\d+)', done.stdout) == ["422", "422"], done.stdout
    quoted = float(re.search(r"is ([0-9.]+) predictive sds", _walk_through()).group(1))
    said = float(re.search(r"is ([0-9.]+) predictive sds", done.stdout).group(1))
    assert said == pytest.approx(quoted, rel=0.02), f"the README quotes {quoted} sds, the service says {said}"
    # step 8: the revision's summary and the rotor's re-identification as quoted, and the renewal's new life
    compact = re.sub(r"\s+", "", done.stdout)
    readme = re.sub(r"\s+", "", re.sub(r"\n#", "", _walk_through()))  # its comments joined, compacted
    for quote in (r'"summary":"[^"]+"', r'"component":"rotor","unit_id":"f4","n_particles":\{[^}]*\},'
                  r'"disturbance_scale":\{[^}]*\},"kept":(?:true|false),"unit_removed":(?:true|false)'):
        quoted_text = re.search(quote, readme).group(0)
        assert quoted_text in compact, f"the README quotes {quoted_text}; the service said otherwise"
    assert '"revision":2,' in compact and '"renewal":"repair"' in compact and '"life":2' in compact
