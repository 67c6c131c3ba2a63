"""Frame sources — the I/O half of the sender, kept apart from estimation.

One interface: `read()` gives the next `Captured(frame, t_ns)` — an OpenCV BGR uint8 frame and
its capture time on the monotonic clock (ns) — or None when the source has ended; `close()`
releases the device. Three kinds:

- `CameraCapture`: a webcam through `cv2.VideoCapture`, by index (0, 1, …) or device path
  (/dev/video0), with the resolution and frame rate asked for (the camera may give others: see
  `width`/`height`/`fps`). A camera that does not open or delivers no frame raises
  `CaptureError` with one line.
- `VideoCapture`: a video file, frame-exact (every frame in order, none dropped or repeated).
  Real time (`realtime=True`): frame i is handed over at start + i / fps and stamped then;
  as fast as possible: frames are stamped on the video's own timeline (start + i / fps), so the
  estimator's filters see the recorded motion whatever the processing speed. `start` is the
  clock when the first frame is read, unless given.
- `HidGazeCapture`: a HID eye tracker (sender/hid_tracker.py) — not frames but gaze samples:
  `read()` gives `HidSample`s with the gaze point already on the screen plane in the display
  frame (metres), the eye positions and the tracker's blinks.

Clocks and sleeps are injected so tests drive time.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple, Protocol

import cv2
import numpy as np

from gazelink.errors import UserError
from gazelink.protocol.messages import Eyes
from gazelink.sender.video_log import load_frame_times

if TYPE_CHECKING:  # the HID tracker's module loads only for HID users
    from gazelink.sender.hid_reports import ScreenSize
    from gazelink.sender.hid_tracker import HidTracker

log = logging.getLogger("gazelink.send.capture")


class CaptureError(UserError, OSError):
    """A source that cannot deliver: no such camera, an unreadable video, a device gone."""


class Captured(NamedTuple):
    frame: np.ndarray
    t_ns: int


class FrameSource(Protocol):
    width: int
    height: int
    fps: float

    def read(self) -> Captured | None: ...

    def close(self) -> None: ...


@contextlib.contextmanager
def _quiet_opencv() -> Iterator[None]:
    """OpenCV (and the FFmpeg inside it, which writes to file descriptor 2 directly) print their
    own complaints about a missing device or an undecodable file; ours is the one clear line."""
    level = cv2.utils.logging.getLogLevel()
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
    saved = None
    try:
        sys.stderr.flush()
        saved = os.dup(2)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 2)
        os.close(devnull)
    except OSError:  # no file descriptor 2 to borrow: keep the noise
        saved = None
    try:
        yield
    finally:
        if saved is not None:
            os.dup2(saved, 2)
            os.close(saved)
        cv2.utils.logging.setLogLevel(level)


def video_devices() -> list[str]:
    """The V4L2 capture devices on this machine (Linux), for error messages."""
    return sorted(str(p) for p in Path("/dev").glob("video*"))


def _open_capture(target: int | str) -> cv2.VideoCapture:
    with _quiet_opencv():
        return cv2.VideoCapture(target)


def parse_camera(spec: str) -> int | str:
    """"0" → camera index 0; anything else is a device path (or a URL OpenCV understands)."""
    text = spec.strip()
    if text.isdigit():
        return int(text)
    return text


class CameraCapture:
    """A webcam. `device`: an index or a device path. Frames are stamped when `read` returns
    them (the driver's own timestamps are not reliable across backends)."""

    def __init__(self, device: int | str, width: int = 640, height: int = 480, fps: float = 30.0, *,
                 clock: Callable[[], int] = time.monotonic_ns,
                 opener: Callable[[int | str], cv2.VideoCapture] = _open_capture) -> None:
        self.device = device
        self._clock = clock
        what = f"camera {device}" if isinstance(device, int) else f"camera device {device}"
        if isinstance(device, str) and not device.startswith(("/dev/", "rtsp:", "http:", "https:")) \
                and not os.path.exists(device):
            raise CaptureError(f"no {what}: no such file or device")
        cap = opener(device)
        if not cap.isOpened():
            cap.release()
            devices = video_devices()
            raise CaptureError(f"no {what}: it does not exist or cannot be opened (video devices here: "
                               f"{', '.join(devices) if devices else 'none'})")
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        cap.set(cv2.CAP_PROP_FPS, fps)
        # one driver buffer: after a slow frame the next read is the newest exposure, not a queue
        # of older ones (each queued frame is a frame period of latency the stamps do not show)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        self._cap = cap
        with _quiet_opencv():
            ok, frame = cap.read()
        if not ok or frame is None:
            cap.release()
            raise CaptureError(f"{what} opened but delivers no frames")
        self._first: np.ndarray | None = frame
        self._first_t = self._clock()
        self.height, self.width = frame.shape[:2]
        got_fps = cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(got_fps) if got_fps and 1 <= got_fps <= 1000 else float(fps)
        if (self.width, self.height) != (width, height):
            log.warning("%s gives %d×%d frames, not the %d×%d asked for", what, self.width, self.height,
                        width, height)
        self.frames = 0
        self._what = what

    def read(self) -> Captured | None:
        if self._first is not None:
            frame, t, self._first = self._first, self._first_t, None
            self.frames += 1
            return Captured(_bgr(frame), t)
        ok, frame = self._cap.read()
        t = self._clock()
        if not ok or frame is None:
            raise CaptureError(f"{self._what} stopped delivering frames (unplugged?)")
        self.frames += 1
        return Captured(_bgr(frame), t)

    def close(self) -> None:
        self._cap.release()


def _bgr(frame: np.ndarray) -> np.ndarray:
    """Cameras may hand over grey or BGRA frames; the estimator takes BGR."""
    if frame.ndim == 2:
        return cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
    if frame.shape[2] == 4:
        return cv2.cvtColor(frame, cv2.COLOR_BGRA2BGR)
    return frame


class VideoCapture:
    """A video file, every frame in order. See the module docstring for the two timings."""

    def __init__(self, path: str | Path, *, realtime: bool = True, start_ns: int | None = None,
                 clock: Callable[[], int] = time.monotonic_ns,
                 sleep: Callable[[float], None] = time.sleep, fps: float | None = None) -> None:
        p = Path(path)
        if not p.is_file():
            raise CaptureError(f"{p}: no such video file")
        cap = _open_capture(str(p))
        if not cap.isOpened():
            cap.release()
            raise CaptureError(f"{p}: not a video OpenCV can read")
        with _quiet_opencv():
            ok, frame = cap.read()
        if not ok or frame is None:
            cap.release()
            raise CaptureError(f"{p}: unreadable video (no decodable frame)")
        self.path = p
        self._cap = cap
        self._pending: deque[np.ndarray] = deque([frame])
        self.height, self.width = frame.shape[:2]
        got = cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps if fps is not None else (got if got and 1 <= got <= 1000 else 30.0))
        self.frame_count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.realtime = realtime
        self._clock = clock
        self._sleep = sleep
        self._start = start_ns  # None: the timeline starts when the first frame is read
        self.index = 0  # frames handed over
        self._ended = False
        self._exhausted = False  # a read ahead (`prefetch`) found the end
        # a video logged beside a recording keeps its frames' original capture times
        self.frame_times = load_frame_times(p)

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.fps)

    def due_ns(self, index: int | None = None) -> int:
        """When frame `index` (default: the next) was captured on this source's timeline."""
        if self._start is None:
            self._start = self._clock()
        i = self.index if index is None else index
        times = self.frame_times
        if times and i < len(times):
            return self._start + times[i] - times[0]
        return self._start + round(i * 1e9 / self.fps)

    def read(self) -> Captured | None:
        if self._ended:
            return None
        if self._pending:
            frame = self._pending.popleft()
        else:
            got: np.ndarray | None = None
            if not self._exhausted:  # (a read ahead that met the end: the end, as a read here would say)
                ok, got = self._cap.read()
                got = got if ok else None
            if got is None:
                self._ended = True
                if self.frame_count and self.index < self.frame_count - 1:
                    log.warning("%s: ended after %d of %d frames (damaged?)", self.path, self.index,
                                self.frame_count)
                return None
            frame = got
        due = self.due_ns()
        if self.realtime:
            wait = due - self._clock()
            if wait > 0:
                self._sleep(wait / 1e9)
        self.index += 1
        return Captured(_bgr(frame), due)

    def prefetch(self) -> None:
        """Decode the next frame now, between frames, so that `read` at its due time only hands
        it over: a camera's frame is decoded by the time it is stamped, and a file standing in
        for one should not add its decode (~4 ms for 640×480 FFV1 on one core) to the latency."""
        if self._ended or self._exhausted or self._pending:
            return
        ok, frame = self._cap.read()
        if ok and frame is not None:
            self._pending.append(frame)
        else:
            self._exhausted = True

    def close(self) -> None:
        self._cap.release()


# --- HID eye tracker ----------------------------------------------------------------------------


@dataclass(frozen=True)
class HidSample:
    """One tracker sample in the display frame (metres): the gaze point on the screen plane,
    the eye positions (None when the tracker lost that eye) and the tracker's blinks/winks that
    ended with this sample."""

    t_ns: int
    gaze: tuple[float, float] | None
    left_eye: tuple[float, float, float] | None
    right_eye: tuple[float, float, float] | None
    head: tuple[float, float, float] | None
    blinks: tuple[tuple[Eyes, int, int], ...] = ()  # (eyes, start_ns, duration_ns)


class HidGazeCapture:
    """Adapter over sender.hid_tracker.HidTracker: polls it and hands over samples one by one.
    `read()` waits (polling every `poll_s`) up to `timeout_s` for the next sample; None after
    that means the tracker sent nothing (the send loop keeps publishing LOST)."""

    def __init__(self, tracker: HidTracker, *, poll_s: float = 0.002, timeout_s: float = 0.1,
                 clock: Callable[[], int] = time.monotonic_ns,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        from gazelink.sender.hid_blinks import DropoutBlinkDetector  # noqa: PLC0415 - only HID users need it

        self.tracker = tracker
        self._blinks = DropoutBlinkDetector()
        self._queue: deque[HidSample] = deque()
        self._poll_s, self._timeout_s = poll_s, timeout_s
        self._clock, self._sleep = clock, sleep
        self.samples = 0

    @classmethod
    def open(cls, selector: str | None = None, *, default_screen: ScreenSize | None = None,
             clock: Callable[[], int] = time.monotonic_ns, api: object = None) -> HidGazeCapture:
        """Find and open the tracker (sender.hid_tracker.HidTracker.open); `default_screen` is
        the screen size to assume when the device reports none (a ScreenSize)."""
        from gazelink.sender.hid_tracker import HidTracker  # noqa: PLC0415

        tracker = HidTracker.open(selector, default_screen=default_screen, api=api, clock=clock)
        return cls(tracker, clock=clock)

    def _fill(self) -> None:
        for reading in self.tracker.poll():
            s = reading.sample
            events = self._blinks.update(reading.capture_ns, s.left_eye is not None, s.right_eye is not None)
            self._queue.append(HidSample(reading.capture_ns, s.gaze, s.left_eye, s.right_eye, s.head,
                                         tuple((e.eyes, e.start_ns, e.duration_ns) for e in events)))

    def read(self) -> HidSample | None:
        deadline = self._clock() + int(self._timeout_s * 1e9)
        while not self._queue:
            self._fill()
            if self._queue or self._clock() >= deadline:
                break
            self._sleep(self._poll_s)
        if not self._queue:
            return None
        self.samples += 1
        return self._queue.popleft()

    def close(self) -> None:
        self.tracker.close()
