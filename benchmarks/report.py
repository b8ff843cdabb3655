"""What the benchmark scripts share: print a markdown report and keep it, with its raw rows, beside ``--out``."""

from __future__ import annotations

import json
from pathlib import Path


def write(text: str, header: str, rows: list[dict], out: str | None) -> None:
    """Print ``text``; with ``out``, write ``{"header", "rows"}`` as JSON there and ``text`` as .md beside it."""
    print(text)
    if out:
        Path(out).write_text(json.dumps({"header": header, "rows": rows}, indent=2))
        Path(out).with_suffix(".md").write_text(text + "\n")
