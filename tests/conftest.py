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
