"""`graspdb serve` refuses, with a one-line reason, what it cannot run (the full run is in
tests/integration/test_serve.py)."""
from __future__ import annotations

import pytest

from graspdb.cli import CLIError, main
from graspdb.commands.serve import claim
from graspdb.settings import get_settings


@pytest.fixture
def env(monkeypatch):
    def set_env(**values: str) -> None:
        for name in ("GRASPDB_STORE", "GRASPDB_REDIS_URL", "GRASPDB_REDIS_DIR"):
            monkeypatch.delenv(name, raising=False)
        for name, value in values.items():
            monkeypatch.setenv(f"GRASPDB_{name.upper()}", value)
        get_settings.cache_clear()

    yield set_env
    get_settings.cache_clear()


def test_no_build_with_a_missing_store_fails_naming_it(env, tmp_path, capsys):
    env(store=str(tmp_path / "nowhere"))
    assert main(["serve", "--no-build"]) == 2
    assert f"no usable store at {tmp_path / 'nowhere'}" in capsys.readouterr().err


def test_api_only_needs_a_redis_url(env, tiny_store, capsys):
    env(store=str(tiny_store))
    assert main(["serve", "--workers", "0"]) == 2
    assert "needs GRASPDB_REDIS_URL" in capsys.readouterr().err


def test_two_servers_cannot_share_one_embedded_redis(tmp_path):
    first = claim(tmp_path)
    with pytest.raises(CLIError, match="another graspdb serve"):
        claim(tmp_path)
    first.close()
    claim(tmp_path).close()  # free again once the first has stopped
