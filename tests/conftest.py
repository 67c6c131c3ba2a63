from __future__ import annotations

import os
from pathlib import Path

import pytest

GOLDEN = Path(__file__).parent / "golden"
REGEN = os.environ.get("GAZELINK_REGEN_GOLDEN") == "1"


@pytest.fixture
def golden_bytes():
    """Compare bytes with a golden file; GAZELINK_REGEN_GOLDEN=1 rewrites it instead."""

    def check(name: str, data: bytes) -> None:
        path = GOLDEN / name
        if REGEN:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        assert path.exists(), f"missing golden file {path}; run with GAZELINK_REGEN_GOLDEN=1"
        assert data == path.read_bytes(), f"{name} differs from its golden file"

    return check


@pytest.fixture
def xvfb():
    """A private X server (Xvfb) for window tests; yields its DISPLAY."""
    import os
    import subprocess
    import time

    display = f":{90 + os.getpid() % 100}"
    proc = subprocess.Popen(["Xvfb", display, "-screen", "0", "800x600x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for _ in range(100):
        if os.path.exists(f"/tmp/.X11-unix/X{display[1:]}"):
            break
        time.sleep(0.05)
    yield display
    proc.terminate()
    proc.wait(timeout=10)
