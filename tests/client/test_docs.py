"""The integration script of docs/client.md runs as written against a live service."""

from __future__ import annotations

import re
import subprocess
import sys

from tests.client.live import REPO, LiveServer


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
