"""Where every benchmark writes (``docs/results/bench_<name>.md`` and ``.json``) and which store it reads."""
from __future__ import annotations

import json
from pathlib import Path

OUT = Path(__file__).resolve().parent.parent / "docs" / "results"


def write_report(name: str, lines: list[str], result: dict) -> None:
    """Write the markdown ``lines`` and the ``result`` numbers of benchmark ``name``; print the table."""
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"bench_{name}.md").write_text("\n".join(lines) + "\n")
    (OUT / f"bench_{name}.json").write_text(json.dumps(result, indent=1) + "\n")
    print("\n".join(lines))


def default_store() -> Path:
    """The store a benchmark measures by default: the served one (settings), else the tiny one if only that is built."""
    from graspdb.settings import get_settings

    settings = get_settings()
    return next((p for p in (settings.store_path(), settings.store_path("tiny")) if (p / "manifest.json").exists()),
                settings.store_path())
