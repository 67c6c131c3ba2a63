"""What every bench does with its result: one JSON file (its folder made), and a line saying where."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def write_result(path: Path, result: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {path}")
