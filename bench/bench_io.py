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


def pin_one_cpu(cpu: int | None) -> int:
    """Pin this process to `cpu` (default: the last CPU it may use), so a bench's figures are
    one core's, whatever else runs on the others; returns the CPU."""
    chosen = cpu if cpu is not None else max(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {chosen})
    return chosen


class OnePass:
    """A camera that gives each frame of a `MemoryCamera`'s clip once, then None (the end of
    the clip), as a live source ends; `realtime` as the source should treat it."""

    def __init__(self, camera: Any, frames: int, realtime: bool = True) -> None:
        self._camera, self._frames = camera, frames
        self.width, self.height, self.fps, self.realtime = camera.width, camera.height, camera.fps, realtime

    def due_ns(self) -> int:
        return int(self._camera.due_ns())

    def read(self) -> Any:
        return self._camera.read() if self._camera.index < self._frames else None

    def close(self) -> None:
        pass
