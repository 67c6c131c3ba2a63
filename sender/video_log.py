"""The camera video beside a recording: what the camera saw, lossless, with each frame's
capture time, so the estimator can be re-run offline on exactly those frames.

    NAME.mkv          FFV1 (lossless; H.264 has no encoder here)
    NAME.mkv.frames   text: a header line "gazelink-frames 1", then one line per frame:
                      "<index> <capture_ns>" (the sender's CLOCK_MONOTONIC)

The frame list is written and flushed line by line, so a killed sender leaves a list that matches
the frames the video file kept. `sender.capture.VideoCapture` replays such a video with its
original timing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Generic, Protocol, TextIO, TypeVar

import cv2
import numpy as np

from gazelink.errors import OutputExists, UserError

HEADER = "gazelink-frames 1"
SUFFIX = ".frames"


class VideoLogError(UserError, ValueError):
    pass


def frames_path(video: str | Path) -> Path:
    p = Path(video)
    return p.with_name(p.name + SUFFIX)


class VideoLog:
    """Appends frames to a lossless video and their capture times to its frame list."""

    def __init__(self, path: str | Path, width: int, height: int, fps: float, *, force: bool = False) -> None:
        self.path = Path(path)
        times = frames_path(self.path)
        for p in (self.path, times):
            if p.exists() and not force:
                raise OutputExists(p)
        self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter.fourcc(*"FFV1"), fps, (width, height))
        if not self._writer.isOpened():
            raise VideoLogError(f"{self.path}: cannot write an FFV1 video here")
        self._times: TextIO = open(times, "w", encoding="ascii", buffering=1)  # noqa: SIM115
        self._times.write(HEADER + "\n")
        self.size = (width, height)
        self.frames = 0

    def write(self, frame_bgr: np.ndarray, capture_ns: int) -> None:
        h, w = frame_bgr.shape[:2]
        if (w, h) != self.size:
            raise ValueError(f"frame of {w}×{h} in a {self.size[0]}×{self.size[1]} video log")
        self._writer.write(frame_bgr)
        self._times.write(f"{self.frames} {capture_ns}\n")
        self.frames += 1

    def close(self) -> None:
        self._writer.release()
        self._times.close()


def load_frame_times(video: str | Path) -> list[int] | None:
    """The capture times of a logged video's frames, or None when it has no frame list."""
    path = frames_path(video)
    if not path.exists():
        return None
    try:
        lines = path.read_text(encoding="ascii").splitlines(keepends=True)
    except (OSError, UnicodeDecodeError) as exc:
        raise VideoLogError(f"{path}: unreadable frame list ({exc})") from None
    if not lines or lines[0].strip() != HEADER:
        raise VideoLogError(f"{path}: line 1: expected {HEADER!r}")
    times: list[int] = []
    for n, line in enumerate(lines[1:], start=2):
        parts = line.split()
        well_formed = len(parts) == 2 and all(p.isdigit() for p in parts)
        in_order = well_formed and int(parts[0]) == len(times) and (not times or int(parts[1]) >= times[-1])
        if not in_order:
            if n == len(lines) and not line.endswith("\n"):
                break  # the last line, cut short by a crash
            what = "out of order" if well_formed else "expected '<index> <capture_ns>'"
            raise VideoLogError(f"{path}: line {n}: frame {parts[0] if parts else '?'} {what}")
        times.append(int(parts[1]))
    return times


_Got = TypeVar("_Got", bound="tuple[np.ndarray, int]", covariant=True)


class _Frames(Protocol[_Got]):
    """sender.capture.FrameSource, whose `read` gives a (frame, capture ns) Captured; not imported
    from there, since sender.capture imports this module."""

    width: int
    height: int
    fps: float

    def read(self) -> _Got | None: ...

    def close(self) -> None: ...


class LoggedCapture(Generic[_Got]):
    """A frame source that also logs every frame it hands over (what the estimator saw). Generic in
    what `read` gives, so a logged FrameSource is a FrameSource still."""

    def __init__(self, source: _Frames[_Got], log: VideoLog) -> None:
        self._source = source
        self.log = log
        self.width, self.height, self.fps = source.width, source.height, source.fps

    def read(self) -> _Got | None:
        got = self._source.read()
        if got is not None:
            self.log.write(got[0], got[1])
        return got

    def close(self) -> None:
        self._source.close()
        self.log.close()
