"""The README documents every setting and starts with the two commands."""
from __future__ import annotations

from graspdb.settings import REPO_ROOT, Settings


def test_every_setting_has_a_row_in_the_readme_configuration_table():
    readme = (REPO_ROOT / "README.md").read_text()
    missing = [name for name in Settings.model_fields if f"| `GRASPDB_{name.upper()}` |" not in readme]
    assert not missing, f"README configuration table lacks {missing}"


def test_the_first_commands_are_make_run_and_make_test():
    readme = (REPO_ROOT / "README.md").read_text()
    first_block = readme.split("```sh", 1)[1].split("```", 1)[0].split()
    assert first_block[:2] == ["make", "run"] and "test" in first_block
