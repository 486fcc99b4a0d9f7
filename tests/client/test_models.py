"""``app/client/models.py`` is what datamodel-codegen makes of the committed openapi/openapi.json."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
MODELS = REPO / "app" / "client" / "models.py"
FIX = ("app/client/models.py is stale: regenerate it from openapi/openapi.json with `make openapi` "
       "(or `.venv/bin/datamodel-codegen`, which reads its settings from pyproject.toml) and commit it")


def test_the_committed_models_are_the_generated_ones() -> None:
    """``datamodel-codegen --check`` generates the file in memory (the formatting depends on where it
    is written, so it is compared in place) and prints the difference when there is one."""
    tool = Path(sys.executable).with_name("datamodel-codegen")
    found = str(tool) if tool.exists() else shutil.which("datamodel-codegen")
    assert found, "datamodel-codegen is not installed (it is in the dev extra: make install)"
    run = subprocess.run([found, "--check"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, f"{FIX}\n{(run.stdout + run.stderr)[:3000]}"


def test_every_schema_of_the_document_is_a_model() -> None:
    import json

    from app.client import models

    schemas = json.loads((REPO / "openapi" / "openapi.json").read_text(encoding="utf-8"))["components"]["schemas"]
    names = {name.replace("-", "") for name in schemas}
    missing = sorted(n for n in names if not hasattr(models, n))
    assert not missing, f"{FIX}; missing: {missing}"
