"""Where every benchmark writes: ``docs/results/bench_<name>.md`` and ``.json``."""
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
