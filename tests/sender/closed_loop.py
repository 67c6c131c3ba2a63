"""Shared fixtures of the closed-loop sender tests: the real landmark models, and our own avatar
rendered by the receiver as site a's webcam sees it (gazelink/camera_sim.py), small and on the fly.

Import the fixtures into a test module: `from tests.sender.closed_loop import landmarker, sim, ...`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.support import clips, system
from gazelink.camera_sim import Lighting, WebcamSimulator
from gazelink.protocol.layout import load_layout
from gazelink.sender.camera_config import CameraConfig
from gazelink.sender.landmarks import IrisModel

SITE = "a"
REMOTE = "b"
#: 1 cm above the display's top edge, centred, tilted 12° down at the seated viewer.
CAMERA = CameraConfig(pitch_deg=12.0)
REST = (0.0, 0.03, 0.65)  # the seated viewer's eye midpoint, display frame
LAYOUT_WITH_CAMERA = """
[camera]
pitch_deg = 12.0
"""


@pytest.fixture(scope="session")
def layout():
    return load_layout()


@pytest.fixture(scope="session")
def landmarker():
    from gazelink.sender.landmarks import load_landmarker

    return load_landmarker()


@pytest.fixture(scope="session")
def sim(layout):
    from gazelink.models.gltf import load_default_avatar

    system.require("EGL")  # with EGL here, a failure to render is a failure, not a skip
    s = WebcamSimulator(layout, SITE, load_default_avatar(), CAMERA, samples=0)
    yield s
    s.release()


@pytest.fixture(scope="session")
def layout_file(tmp_path_factory) -> Path:
    """The bundled layout plus this camera's [camera] table, as a file for the CLI."""
    from gazelink.protocol.layout import default_layout_text

    path = tmp_path_factory.mktemp("layout") / "session.toml"
    path.write_text(default_layout_text() + LAYOUT_WITH_CAMERA)
    return path


def render_shots(sim: WebcamSimulator, shots) -> list[np.ndarray]:
    return [frame for frame, _ in clips.render(sim, shots)]


def quiet(seed: int = 0) -> Lighting:
    return Lighting(noise=1.0, seed=seed)


class CountingIris(IrisModel):
    """The real iris model, counting its inference runs (one per eye)."""

    def __init__(self, model) -> None:
        super().__init__(self)
        self.runs = 0
        self._inner = model

    def run_many(self, xs):
        self.runs += len(xs)
        return self._inner.run_many(xs)

    @property
    def lanes(self) -> int:
        return self._inner.lanes

    @property
    def pairs(self) -> bool:
        return self._inner.pairs

    @property
    def input_shape(self) -> tuple[int, ...]:
        return self._inner.input_shape

    @property
    def input_dtype(self):
        return self._inner.input_dtype

    @property
    def precision(self) -> str:
        return self._inner.precision
