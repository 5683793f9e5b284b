"""The one settings object: GRASPDB_* environment variables, validated, all documented."""
from __future__ import annotations

import re

import pytest
from pydantic import ValidationError

from graspdb.settings import REPO_ROOT, Settings


def test_environment_variables_are_read_and_typed(monkeypatch):
    monkeypatch.setenv("GRASPDB_MAX_POINTS", "1234")
    monkeypatch.setenv("GRASPDB_WAIT_DEFAULT", "2.5")
    monkeypatch.setenv("GRASPDB_API_KEY", "s3cret")
    settings = Settings()
    assert settings.max_points == 1234 and settings.wait_default == 2.5
    assert settings.api_key.get_secret_value() == "s3cret" and "s3cret" not in repr(settings)


def test_bad_values_are_refused(monkeypatch):
    monkeypatch.setenv("GRASPDB_MAX_BODY_BYTES", "0")
    with pytest.raises(ValidationError, match="max_body_bytes"):
        Settings()


def test_store_path_defaults_to_the_profile_directory():
    assert Settings(profile="tiny", store=None).store_path() == REPO_ROOT / "models_store" / "data" / "tiny"
    assert str(Settings(store="/data/store").store_path()) == "/data/store"


def test_every_setting_is_documented_in_docs_service_md():
    documented = set(re.findall(r"`GRASPDB_([A-Z_]+)`", (REPO_ROOT / "docs" / "service.md").read_text()))
    missing = {name.upper() for name in Settings.model_fields} - documented
    assert not missing, f"add these to the configuration table of docs/service.md: {sorted(missing)}"
