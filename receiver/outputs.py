"""Where rendered frames go: a video file (its codec chosen by its suffix), a folder of PNGs.

WebM/VP9 is the default because every current browser plays it (the demo's report page embeds
it). It is encoded through PyAV, which lets the receiver ask libvpx for its real-time mode: on
VM B (AVX2, loaded) that costs 3-6 ms per 640×360 frame, where OpenCV's VideoWriter, which
cannot pass encoder options, takes 30-40 ms in libvpx's default mode — more than a 30 fps
frame period, so the receiver fell behind. FFV1 in Matroska is lossless, for tests and tools
that need the exact frames back; MPEG-4 Part 2 stays for players that want an .mp4 (VLC, mpv,
ffmpeg — browsers do not play it); both are written by OpenCV.
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path
from typing import Protocol, TextIO

import cv2
import numpy as np

from gazelink.errors import UserError

#: suffix -> (codec, what it is); "VP9" goes through PyAV, the others are OpenCV fourccs
VIDEO_CODECS: dict[str, tuple[str, str]] = {
    ".webm": ("VP9", "WebM/VP9, plays in browsers"),
    ".mkv": ("FFV1", "Matroska/FFV1, lossless"),
    ".mp4": ("mp4v", "MPEG-4 Part 2, not for browsers"),
}
#: libvpx in real-time mode at its fastest speed, constant quality (crf) rather than libvpx's
#: default 256 kbit/s target; one thread, so the encoder never takes the renderer's core
VP9_OPTIONS = {"deadline": "realtime", "cpu-used": "8", "crf": "30", "b": "0"}
#: the suffix of a video nobody asked a particular format for
DEFAULT_VIDEO_SUFFIX = ".webm"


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


def video_codec(path: str | Path) -> tuple[str, str]:
    """(fourcc, description) for a video path; ValueError names the suffixes there are."""
    suffix = Path(path).suffix.lower()
    if suffix not in VIDEO_CODECS:
        known = ", ".join(f"{s} ({d})" for s, (_, d) in VIDEO_CODECS.items())
        raise OutputError(f"{path}: unknown video suffix {suffix or '(none)'!r}; use one of {known}")
    return VIDEO_CODECS[suffix]


def unused_path(path: str | Path) -> Path:
    """`path` if nothing is there yet, else the first free NAME-2.EXT, NAME-3.EXT, ...: for an
    output nobody named, so a second run neither fails nor overwrites the first one's."""
    path = Path(path)
    n = 1
    candidate = path
    while candidate.exists():
        n += 1
        candidate = path.with_name(f"{path.stem}-{n}{path.suffix}")
    return candidate


class VideoSink:
    """A video file whose codec its suffix picks (VIDEO_CODECS): .webm, .mkv or .mp4."""

    def __init__(self, path: str | Path, width: int, height: int, fps: float) -> None:
        self.path = Path(path)
        codec, what = video_codec(self.path)
        _folder(self.path.parent)
        self._impl: _Vp9Writer | _OpenCvWriter = (
            _Vp9Writer(self.path, width, height, fps) if codec == "VP9"
            else _OpenCvWriter(self.path, codec, what, width, height, fps))
        self.frames = 0

    def write(self, rgb: np.ndarray) -> None:
        self._impl.write(rgb)
        self.frames += 1

    def close(self) -> None:
        self._impl.close()


class _Vp9Writer:
    def __init__(self, path: Path, width: int, height: int, fps: float) -> None:
        try:
            import av  # only a WebM needs it
        except ImportError:
            raise OutputError(f"{path}: writing WebM needs PyAV (pip install av), a gazelink dependency; "
                          "or write .mkv or .mp4") from None

        try:
            self._container = av.open(str(path), "w", format="webm")
        except OSError as exc:
            raise OutputError(f"cannot open {path} for writing WebM/VP9 video: {exc}") from None
        rate = Fraction(fps).limit_denominator(1001)
        self._stream = self._container.add_stream("libvpx-vp9", rate=rate, options=VP9_OPTIONS)
        self._stream.width, self._stream.height = width, height
        self._stream.pix_fmt = "yuv420p"
        self._stream.codec_context.thread_count = 1
        self._frame_cls = av.VideoFrame
        self._pts = 0

    def write(self, rgb: np.ndarray) -> None:
        frame = self._frame_cls.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame.pts = self._pts  # in 1/fps: one frame per tick
        self._pts += 1
        for packet in self._stream.encode(frame):
            self._container.mux(packet)

    def close(self) -> None:
        for packet in self._stream.encode():  # flush the frames the encoder still holds
            self._container.mux(packet)
        self._container.close()


class _OpenCvWriter:
    def __init__(self, path: Path, fourcc: str, what: str, width: int, height: int, fps: float) -> None:
        self._writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*fourcc), fps, (width, height))
        if not self._writer.isOpened():
            raise OutputError(f"cannot open {path} for writing {what} video")

    def write(self, rgb: np.ndarray) -> None:
        self._writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))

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


class ViewerOutputs:
    """What a viewer writes besides its window: a video, PNG frames and a timeline (JSON lines),
    opened together; if one cannot be opened, those already open are closed again."""

    def __init__(self, video: str | None, frames: str | None, timeline: str | None,
                 width: int, height: int, fps: float) -> None:
        self.sinks: list[FrameSink] = []
        self.timeline: TextIO | None = None
        try:
            if video:
                self.sinks.append(VideoSink(video, width, height, fps))
            if frames:
                self.sinks.append(PngSink(frames))
            if timeline:
                _folder(Path(timeline).parent)
                self.timeline = open(timeline, "w", encoding="utf-8")  # noqa: SIM115 - the loop closes it
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        for sink in self.sinks:
            sink.close()
        if self.timeline is not None:
            self.timeline.close()
