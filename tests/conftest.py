"""Session fixtures shared by all test packages.

``tiny_store`` is a real store built by the real pipeline (``graspdb store build --profile
tiny``). It is cached in ``models_store/data/tiny-test`` (git-ignored; override with
``GRASPDB_TEST_STORE``) and reused while it verifies, so a developer's second test run does not
rebuild it; a fresh clone (CI) builds it once per run.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from graspdb.settings import REPO_ROOT
from models_store.errors import StoreError
from models_store.store import Store


def tiny_store_path() -> Path:
    return Path(os.environ.get("GRASPDB_TEST_STORE", REPO_ROOT / "models_store" / "data" / "tiny-test"))


@pytest.fixture(scope="session")
def tiny_store() -> Store:
    """The verified tiny store (built on first use)."""
    path = tiny_store_path()
    try:
        return Store.open(path)
    except StoreError:
        from models_store.build import build_store

        build_store(path, "tiny", progress=False)
        return Store.open(path)
