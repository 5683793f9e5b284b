"""Session fixtures shared by all test packages.

``tiny_store`` is a real store built by the real pipeline (``graspdb store build --profile
tiny``) at ``models_store/data/tiny`` (git-ignored; ``GRASPDB_STORE`` overrides it), reused
while it verifies and holds every model stage, so a developer's second test run does not
rebuild it; a fresh clone (CI) builds it once per run.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.integration.servers import tiny_store_path


@pytest.fixture(scope="session")
def tiny_store() -> Path:
    """Directory of the verified tiny store (built on first use)."""
    return tiny_store_path()
