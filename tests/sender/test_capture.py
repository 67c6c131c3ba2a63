"""Frame sources: a real video file read frame-exact with both timings, a camera faked at the
cv2.VideoCapture boundary, the HID adapter over a fake tracker, and the bad inputs a user makes
(one clear line each, exit code 2, no traceback)."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass, field

import cv2
import numpy as np
import pytest

from gazelink.protocol.messages import Eyes
from gazelink.sender.capture import CameraCapture, CaptureError, HidGazeCapture, VideoCapture, parse_camera

FPS = 25.0


def write_video(path, frames, fps=FPS):
    h, w = frames[0].shape[:2]
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), fps, (w, h))
    assert out.isOpened()
    for f in frames:
        out.write(f)
    out.release()
    return path


@pytest.fixture
def frames():
    rng = np.random.default_rng(0)
    return [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8) for _ in range(12)]


class FakeClock:
    def __init__(self, t: int = 10_000_000_000) -> None:
        self.t = t
        self.slept: list[float] = []

    def __call__(self) -> int:
        return self.t

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.t += int(round(s * 1e9))


def test_video_is_frame_exact_and_fast_mode_keeps_the_videos_timeline(tmp_path, frames):
    path = write_video(tmp_path / "clip.mkv", frames)
    clock = FakeClock()
    video = VideoCapture(path, realtime=False, start_ns=1_000, clock=clock, sleep=clock.sleep)
    got = []
    while (c := video.read()) is not None:
        got.append(c)
    video.close()
    assert len(got) == len(frames)
    assert all(np.array_equal(g.frame, f) for g, f in zip(got, frames, strict=True))  # lossless, in order
    assert [g.t_ns for g in got] == [1_000 + round(i * 1e9 / FPS) for i in range(len(frames))]
    assert clock.slept == []  # as fast as possible
    assert video.read() is None  # stays ended


def test_video_in_real_time_waits_for_each_frame(tmp_path, frames):
    path = write_video(tmp_path / "clip.mkv", frames[:5])
    clock = FakeClock()
    video = VideoCapture(path, realtime=True, clock=clock, sleep=clock.sleep)
    start = clock.t
    stamps = [c.t_ns for c in iter(video.read, None)]
    assert stamps == [start + round(i * 1e9 / FPS) for i in range(5)]
    assert clock.t == stamps[-1]  # it slept until each frame was due, no longer
    assert len(clock.slept) == 4


def test_bad_video_files_say_so(tmp_path):
    with pytest.raises(CaptureError, match="no such video file"):
        VideoCapture(tmp_path / "missing.mkv")
    junk = tmp_path / "junk.mkv"
    junk.write_bytes(b"\x1aE\xdf\xa3 this is not a video" * 50)
    with pytest.raises(CaptureError, match="junk.mkv"):
        VideoCapture(junk)


@dataclass
class FakeDevice:
    """cv2.VideoCapture's surface, as a camera driver presents it."""

    frames: list
    opened: bool = True
    width: int = 640
    height: int = 480
    settings: dict = field(default_factory=dict)

    def isOpened(self):  # noqa: N802 - OpenCV's name
        return self.opened

    def set(self, prop, value):
        self.settings[prop] = value
        return True

    def get(self, prop):
        return 30.0 if prop == cv2.CAP_PROP_FPS else 0.0

    def read(self):
        if not self.frames:
            return False, None
        return True, self.frames.pop(0)

    def release(self):
        self.opened = False


def test_camera_delivers_frames_stamped_when_read():
    frames = [np.full((480, 640, 3), i, np.uint8) for i in range(3)] + [np.full((480, 640), 7, np.uint8)]
    dev = FakeDevice(list(frames))
    clock = FakeClock()
    cam = CameraCapture(0, 640, 480, 30, clock=clock, opener=lambda target: dev)
    assert (cam.width, cam.height, cam.fps) == (640, 480, 30.0)
    assert dev.settings[cv2.CAP_PROP_FRAME_WIDTH] == 640 and dev.settings[cv2.CAP_PROP_FPS] == 30
    assert dev.settings[cv2.CAP_PROP_BUFFERSIZE] == 1  # the newest frame, never a queue of old ones
    got = []
    for _ in range(4):
        clock.t += 33_000_000
        got.append(cam.read())
    assert [int(g.frame[0, 0, 0]) for g in got] == [0, 1, 2, 7]
    assert got[-1].frame.shape == (480, 640, 3)  # grey frames come out BGR
    assert got[1].t_ns - got[0].t_ns >= 33_000_000
    with pytest.raises(CaptureError, match="stopped delivering"):
        cam.read()
    cam.close()
    assert not dev.opened


def test_a_camera_that_is_not_there():
    with pytest.raises(CaptureError, match="no camera 3: it does not exist"):
        CameraCapture(3, opener=lambda target: FakeDevice([], opened=False))
    with pytest.raises(CaptureError, match="delivers no frames"):
        CameraCapture(0, opener=lambda target: FakeDevice([]))
    with pytest.raises(CaptureError, match="no such file or device"):
        CameraCapture("not/a/device")
    assert parse_camera("2") == 2 and parse_camera("/dev/video0") == "/dev/video0"


@dataclass
class FakeSample:
    sensor_time_us: int | None
    gaze: tuple | None
    left_eye: tuple | None
    right_eye: tuple | None
    head: tuple | None


@dataclass
class FakeReading:
    capture_ns: int
    sample: FakeSample


class FakeTracker:
    """sender.hid_tracker.HidTracker's surface: poll() gives what arrived since the last call."""

    def __init__(self, batches):
        self.batches = list(batches)
        self.closed = False

    def poll(self):
        return self.batches.pop(0) if self.batches else []

    def close(self):
        self.closed = True


def test_hid_adapter_hands_over_samples_and_blinks():
    eye_l, eye_r = (0.03, 0.03, 0.65), (-0.03, 0.03, 0.65)
    ms = 1_000_000
    readings = []
    for i in range(40):
        t = i * 8 * ms
        closed = 10 <= i < 25  # 120 ms without either eye: a blink
        readings.append(FakeReading(t, FakeSample(i, None if closed else (0.01, 0.02), None if closed else eye_l,
                                                  None if closed else eye_r, None)))
    tracker = FakeTracker([readings[:20], [], readings[20:]])
    clock = FakeClock(0)
    cap = HidGazeCapture(tracker, clock=clock, sleep=clock.sleep, timeout_s=0.05)
    got = [cap.read() for _ in range(40)]
    assert [s.t_ns for s in got] == [r.capture_ns for r in readings]
    assert got[0].gaze == (0.01, 0.02) and got[12].gaze is None and got[12].left_eye is None
    blinks = [b for s in got for b in s.blinks]
    assert blinks == [(Eyes.BOTH, 80 * ms, 120 * ms)]
    assert cap.read() is None  # nothing more within the timeout
    cap.close()
    assert tracker.closed


def gazelink(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "gazelink", *args], capture_output=True, text=True,
                          timeout=timeout)


def one_error_line(run):
    assert run.returncode == 2, run.stderr
    assert "Traceback" not in run.stderr, run.stderr
    errors = [line for line in run.stderr.splitlines() if not line[:2].isdigit()]  # drop log lines
    assert len(errors) == 1 and errors[0].startswith("gazelink: error: "), run.stderr
    return errors[0]


def test_send_with_no_camera_at_that_index_says_so_in_one_line():
    line = one_error_line(gazelink("send", "--camera", "3", "--duration", "1", "--bind", "tcp://127.0.0.1:0"))
    assert "no camera 3" in line


def test_send_with_an_unreadable_video_says_so_in_one_line(tmp_path):
    junk = tmp_path / "broken.mkv"
    junk.write_bytes(b"\x1aE\xdf\xa3" + bytes(range(256)) * 40)
    line = one_error_line(gazelink("send", "--video", str(junk), "--duration", "1"))
    assert "broken.mkv" in line
    line = one_error_line(gazelink("send", "--video", str(tmp_path / "none.mkv"), "--duration", "1"))
    assert "no such video file" in line


def test_send_with_no_hid_tracker_says_so_in_one_line():
    line = one_error_line(gazelink("send", "--hid", "--duration", "1"))
    assert "no HID eye tracker" in line or "hid" in line.lower()


def test_iris_threads_takes_a_positive_count_or_the_default():
    from gazelink.commands.common import Fatal
    from gazelink.commands.send import iris_threads
    from gazelink.sender.inference import parallel_threads

    assert iris_threads(None) == iris_threads("") == parallel_threads()
    assert iris_threads("3") == 3
    for bad in ("0", "-1", "two"):
        with pytest.raises(Fatal, match="--iris-threads"):
            iris_threads(bad)


def test_a_video_read_ahead_hands_over_the_same_frames_at_the_same_times(tmp_path, frames):
    """`prefetch` between frames decodes the next one early (its decode then leaves the path from
    the frame's due time to its estimate): every frame still comes once, in order, stamped when
    due, and a read ahead that meets the end ends the video without a warning."""
    path = write_video(tmp_path / "clip.mkv", frames[:6])
    clock = FakeClock()
    plain = VideoCapture(path, realtime=True, clock=clock, sleep=clock.sleep)
    want = [c.frame for c in iter(plain.read, None)]
    clock = FakeClock()
    ahead = VideoCapture(path, realtime=True, clock=clock, sleep=clock.sleep)
    start = clock.t
    got = []
    ahead.prefetch()  # the first frame is decoded already: nothing to do
    while (c := ahead.read()) is not None:
        got.append((c.frame, c.t_ns))
        ahead.prefetch()
        ahead.prefetch()  # twice is once
    assert len(got) == len(want) == 6
    assert all(np.array_equal(g, w) for (g, _), w in zip(got, want, strict=True))
    assert [t - start for _, t in got] == [round(i * 1e9 / FPS) for i in range(6)]
    assert ahead.read() is None
