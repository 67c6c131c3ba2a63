"""Where rendered frames go: an MP4 file, a folder of PNGs."""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from gazelink.errors import UserError


class OutputError(UserError, OSError):
    """An output that cannot be written here: a folder that cannot be made, a file not opened."""


def _folder(path: Path) -> None:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: cannot make a folder for the output here ({exc.strerror})") from None


class FrameSink(Protocol):
    def write(self, rgb: np.ndarray) -> None: ...

    def close(self) -> None: ...


class VideoSink:
    """MPEG-4 Part 2 ('mp4v'): the MP4 codec OpenCV's wheel can write on these machines
    (no H.264 encoder ships); VLC, mpv and ffmpeg play it."""

    def __init__(self, path: str | Path, width: int, height: int, fps: float) -> None:
        self.path = Path(path)
        _folder(self.path.parent)
        self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
        if not self._writer.isOpened():
            raise OutputError(f"cannot open {self.path} for writing MP4 video")
        self.frames = 0

    def write(self, rgb: np.ndarray) -> None:
        self._writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        self.frames += 1

    def close(self) -> None:
        self._writer.release()


class PngSink:
    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        _folder(self.folder)
        self.frames = 0

    def write(self, rgb: np.ndarray) -> None:
        cv2.imwrite(str(self.folder / f"frame-{self.frames:06d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        self.frames += 1

    def close(self) -> None:
        pass
