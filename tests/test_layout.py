"""The tree keeps the shape docs/architecture.md states: layers, the top of workers/, short docstrings, paper keys."""
from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("api", "workers", "models_store", "graspdb", "bench", "tests")


def sources(*roots: str) -> list[Path]:
    return sorted(p for r in roots for p in (ROOT / r).rglob("*.py") if "data" not in p.relative_to(ROOT).parts)


def test_the_import_contracts_hold():
    lint = shutil.which("lint-imports", path=str(Path(sys.executable).parent)) or shutil.which("lint-imports")
    if lint is None:
        pytest.skip("import-linter is not installed (pip install -e '.[test]')")
    run = subprocess.run([lint], cwd=ROOT, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout[-3000:]
    assert "0 broken" in run.stdout


def test_serving_code_never_imports_the_store_build():
    serving = [p for p in sources("api", "workers") + sorted((ROOT / "models_store").glob("*.py"))]
    offenders = [str(p.relative_to(ROOT)) for p in serving if re.search(r"^\s*(from|import) models_store\.build\b",
                                                                        p.read_text(), re.M)]
    assert offenders == []


def test_the_top_of_workers_holds_at_most_ten_modules():
    modules = sorted(p.name for p in (ROOT / "workers").glob("*.py"))
    assert len(modules) <= 10, modules
    assert {"celery_app.py", "tasks.py"} <= set(modules)


def test_no_module_docstring_runs_over_twenty_lines():
    long = {}
    for p in sources(*PACKAGES):
        doc = ast.get_docstring(ast.parse(p.read_text()), clean=False)
        if doc and len(doc.splitlines()) > 20:
            long[str(p.relative_to(ROOT))] = len(doc.splitlines())
    assert long == {}


def test_papers_are_cited_by_key_not_by_seed_file():
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in sources(*PACKAGES) if p.name != "test_layout.py"
            for i, line in enumerate(p.read_text().splitlines(), 1) if "seed-" "00" in line]  # split so this file does not match itself
    assert hits == []
