"""The suite's own layout: no test module imports another test module or a conftest, helpers and
fixtures import nothing of the bench, and the bench imports nothing of the tests.

Shared helpers live in modules not named ``test_*.py`` (tests/helpers.py, tests/processes.py,
tests/ui/browsing.py, ...) and fixtures in ``conftest.py``, which pytest loads itself; so a test
module can be read, moved or deleted without breaking another.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: Test modules outside tests/bench that check the service on the benchmark's own scenarios and data
#: sets (the undeclared-shift scenarios, the worst-case systems, the Virkler panels): what they import
#: is the bench's, so that the figures the bench prints and what these tests pin are the same.
READS_THE_BENCH = frozenset({
    "tests/api/test_rate_shift.py", "tests/api/test_system_limits.py", "tests/estimation/test_shift.py",
    "tests/test_examples.py", "tests/ui/test_browser.py",
})


@cache
def imported_modules(source: str, package: str) -> frozenset[str]:
    """The dotted names ``source`` imports (``from a.b import c`` gives ``a.b`` and ``a.b.c``);
    ``package`` resolves relative imports."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)
    return frozenset(names)


def _is_test_module(name: str) -> bool:
    last = name.rsplit(".", 1)[-1]
    return name.startswith("tests.") and (last.startswith("test_") or last == "conftest")


def _module(path: Path) -> tuple[str, str]:
    """(its path from the repository, its package's dotted name)."""
    rel = path.relative_to(REPO)
    return rel.as_posix(), ".".join(rel.parent.parts)


def _files(top: str) -> list[Path]:
    return sorted(p for p in (REPO / top).rglob("*.py") if "__pycache__" not in p.parts)


def test_no_module_of_the_tests_imports_a_test_module_or_a_conftest() -> None:
    found = []
    for path in _files("tests"):
        rel, package = _module(path)
        found += [(rel, name) for name in sorted(imported_modules(path.read_text(), package)) if _is_test_module(name)]
    assert found == [], "import shared helpers from a helper module instead"


def test_only_the_bench_s_own_tests_and_the_listed_modules_import_the_bench() -> None:
    found = []
    for path in _files("tests"):
        rel, package = _module(path)
        if rel.startswith("tests/bench/") or rel in READS_THE_BENCH:
            continue
        names = imported_modules(path.read_text(), package)
        found += [(rel, name) for name in sorted(names) if name == "bench" or name.startswith("bench.")]
    assert found == []


def test_the_listed_modules_still_read_the_bench() -> None:
    """The list only shrinks: a module that no longer imports the bench leaves it."""
    for rel in sorted(READS_THE_BENCH):
        path = REPO / rel
        names = imported_modules(path.read_text(), _module(path)[1])
        assert any(n == "bench" or n.startswith("bench.") for n in names), rel


def test_the_bench_imports_nothing_of_the_tests() -> None:
    found = []
    for path in _files("bench"):
        rel, package = _module(path)
        names = imported_modules(path.read_text(), package)
        found += [(rel, name) for name in sorted(names) if name == "tests" or name.startswith("tests.")]
    assert found == []


@pytest.mark.parametrize(("source", "package", "flagged"), [
    ("from tests.api.test_durability import _readout", "tests.api", True),
    ("from tests.ui import conftest", "tests.ui", True),
    ("import tests.estimation.test_duty", "tests.estimation", True),
    ("from .test_mapping import GOOD", "tests.bridge", True),
    ("from tests.helpers import readout", "tests.api", False),
    ("from tests.bridge import spb", "tests.bridge", False),
])
def test_the_check_sees_every_form_of_import(source: str, package: str, flagged: bool) -> None:
    assert any(_is_test_module(n) for n in imported_modules(source, package)) is flagged
