"""The layering of app/ (README "Layout"): the web layer reaches the database only through services, and
the pure domain imports nothing of the web or the database.

Every import statement counts, those inside functions and under ``if TYPE_CHECKING:`` too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

APP = Path(__file__).resolve().parents[1] / "app"


def imported_modules(path: Path, root: Path = APP) -> set[str]:
    """Every module an ``import`` or ``from … import`` statement of ``path`` names (absolute names;
    ``root`` is the ``app`` folder, for relative imports)."""
    found: set[str] = set()
    package = ".".join(path.relative_to(root.parent).with_suffix("").parts[:-1])
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parent, base] if base else parent)
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


def offenders(folders: list[str], forbidden: tuple[str, ...], root: Path = APP) -> dict[str, list[str]]:
    """For each module under ``folders`` (of ``root``, the app/ folder), the forbidden modules it imports."""
    out: dict[str, list[str]] = {}
    for folder in folders:
        for path in sorted((root / folder).rglob("*.py")):
            bad = sorted(m for m in imported_modules(path, root)
                         if any(m == f or m.startswith(f + ".") for f in forbidden))
            if bad:
                out[str(path.relative_to(root.parent))] = bad
    return out


def test_routes_and_the_dashboard_reach_the_database_only_through_services() -> None:
    assert offenders(["api/routes", "ui"], ("app.db",)) == {}


def test_the_domain_imports_nothing_of_the_web_or_the_database() -> None:
    web_or_db = ("fastapi", "starlette", "sqlalchemy", "alembic", "app.api", "app.ui", "app.db", "app.services",
                 "app.schemas", "app.client", "app.cli")
    assert offenders(["estimation", "fram"], web_or_db) == {}


@pytest.mark.parametrize("statement", [
    "from app.db.models import Asset",
    "import app.db.session",
    "from app.db import models",
    "from ...db.session import get_engine",
    "if TYPE_CHECKING:\n    from app.db.models import System",
    "def f():\n    from app.db.session import get_sessionmaker",
])
def test_the_check_sees_every_form_of_import(tmp_path: Path, statement: str) -> None:
    root = tmp_path / "app"
    (root / "api" / "routes").mkdir(parents=True)
    (root / "api" / "routes" / "things.py").write_text(statement + "\n", encoding="utf-8")
    (root / "api" / "routes" / "clean.py").write_text("from app.services import assets\n", encoding="utf-8")
    found = offenders(["api/routes"], ("app.db",), root)
    assert list(found) == ["app/api/routes/things.py"]
    assert any(m.startswith("app.db.") for m in found["app/api/routes/things.py"])
