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


def test_serve_and_worker_parse_without_importing_the_evaluations_or_the_models():
    # Every process `make run` starts is a `graspdb` command: registering the evaluations imports
    # sklearn, open3d and skops (7 s here), which the supervisor never uses.
    import subprocess
    import sys

    probe = ("import sys; from graspdb.cli import COMMAND_MODULE, build_parser; "
             "build_parser(COMMAND_MODULE['serve']).parse_args(['worker']); "
             "print(sorted(m for m in ('graspdb.evals._common', 'sklearn', 'open3d') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    every = subprocess.run([sys.executable, "-c", probe.replace("COMMAND_MODULE['serve']", "")],
                           capture_output=True, text=True, check=True).stdout
    assert "graspdb.evals._common" in every  # the whole parser (graspdb --help) still lists every eval
