"""What every bench does with its result: one JSON file (its folder made), and a line saying where."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any


def write_result(path: Path, result: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {path}")


def prepare() -> tuple[Path, Path]:
    """What a bench does before it imports numpy or a model runtime: one thread for each numeric
    library (a bench measures one core unless it says otherwise), and the repository's root on
    the path beside bench/. Returns (bench/, the root)."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    here = Path(__file__).resolve().parent
    for folder in (here, here.parent):
        if str(folder) not in sys.path:
            sys.path.insert(0, str(folder))
    return here, here.parent
