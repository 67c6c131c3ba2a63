"""The estimator on two threads (sender.pipeline.PipelinedSource): the same messages and
estimates as the one-thread source, frame for frame; the front thread's errors reach the loop;
close() stops it wherever it is; `--pipeline` takes 1 or 2."""

from __future__ import annotations

import math
import threading

import cv2
import numpy as np
import pytest
from skimage import data

from gazelink.protocol.layout import load_layout
from gazelink.sender.capture import Captured
from gazelink.sender.estimator import GazeEstimator
from gazelink.sender.pipeline import PipelinedSource
from gazelink.sender.sources import EstimatorSource
from tests.sender.closed_loop import CAMERA, SITE, landmarker  # noqa: F401

PERIOD_NS = 33_333_333


class Frames:
    """The camera's edge: frames in memory, each stamped one period after the last."""

    width, height, fps = 640, 480, 30.0

    def __init__(self, frames: list[np.ndarray], fail_at: int | None = None,
                 gate: threading.Event | None = None) -> None:
        self._frames = frames
        self._fail_at = fail_at
        self._gate = gate
        self.index = 0
        self.closed = False

    def read(self) -> Captured | None:
        if self._gate is not None and self.index >= 1:
            self._gate.wait()  # hold the second read until the test lets it go
        if self.index == self._fail_at:
            raise OSError("the camera went away")
        if self.index >= len(self._frames):
            return None
        frame = self._frames[self.index]
        self.index += 1
        return Captured(frame, self.index * PERIOD_NS)

    def close(self) -> None:
        self.closed = True


def moving_photo(n: int) -> list[np.ndarray]:
    """The astronaut photo held still for 12 frames (the mesh reused, and refreshed between
    frames), drifting and rolling a little, three frames with nobody, the photo again (tracking,
    LOST and a new detection)."""
    photo = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR)
    out = []
    for i in range(n):
        m = cv2.getRotationMatrix2D((224.0, 120.0), 4 * math.sin(i / 6), 0.9)
        m[:, 2] += (96 + 12 * math.sin(i / 5), 30 + 4 * math.cos(i / 7))
        out.append(cv2.warpAffine(photo, m, (640, 480), borderValue=(90, 90, 90)))
    return [out[0]] * 12 + out[: n // 2] + [np.full((480, 640, 3), 90, np.uint8)] * 3 + out[n // 2:]


def estimator(lmk) -> GazeEstimator:
    return GazeEstimator(lmk, CAMERA, load_layout(), SITE)


def run_one_thread(lmk, frames):
    source = EstimatorSource(Frames(frames), estimator(lmk), clock=lambda: 0)
    out = []
    while source.next_time() is not None:
        msgs = source.take(0)
        if msgs:
            out.append((msgs, source.last))
        source.idle()  # as the send loop does once the messages are out: the mesh's refresh
    return out


def run_two_threads(lmk, frames):
    source = PipelinedSource(Frames(frames), estimator(lmk), clock=lambda: 0)
    out = []
    try:
        while source.next_time() is not None:
            msgs = source.take(0)
            if msgs:
                out.append((msgs, source.last))
    finally:
        source.close()
    return out, source


def test_two_threads_give_the_one_threads_messages_frame_for_frame(landmarker):  # noqa: F811
    frames = moving_photo(40)
    one = run_one_thread(landmarker, frames)
    two, source = run_two_threads(landmarker, frames)
    assert len(one) == len(two) == len(frames) and source.frames == len(frames)
    assert source.lost == 3
    for (m1, r1), (m2, r2) in zip(one, two, strict=True):
        assert [s.body for s in m1] == [s.body for s in m2]
        assert [s.capture_ns for s in m1] == [s.capture_ns for s in m2]
        f1, f2 = r1.landmarks.face, r2.landmarks.face
        assert (f1 is None) == (f2 is None) and r1.landmarks.stage == r2.landmarks.stage
        if f1 is not None:
            assert np.array_equal(f1.landmarks, f2.landmarks)
            for e1, e2 in ((f1.left_eye, f2.left_eye), (f1.right_eye, f2.right_eye)):
                assert np.array_equal(e1.iris, e2.iris) and e1.age == e2.age
    # on the still frames the mesh ran on the first two (the crop settling), then was reused, and
    # its refresh (due every 10) was done between frames — on the front thread with two: the
    # twelfth frame reuses a run one frame old
    faces = [r.landmarks.face for _, r in two[:12]]
    assert all(f.mesh_reused for f in faces[2:]) and faces[11].reference.age == 1


def test_the_front_threads_error_is_raised_on_the_loops_thread(landmarker):  # noqa: F811
    capture = Frames(moving_photo(6), fail_at=2)
    source = PipelinedSource(capture, estimator(landmarker), clock=lambda: 0)
    assert source.take(0) and source.take(0)
    with pytest.raises(OSError, match="went away"):
        source.take(0)
    assert source.next_time() is None
    source.close()
    assert capture.closed


def test_close_stops_the_front_thread_while_it_waits(landmarker):  # noqa: F811
    gate = threading.Event()
    capture = Frames(moving_photo(8), gate=gate)
    source = PipelinedSource(capture, estimator(landmarker), clock=lambda: 0)
    assert source.take(0)  # the first frame; the front now waits on the camera's next
    gate.set()
    source.close()  # it may be reading, starting, or waiting on the full hand-over: it stops
    assert not source._front.is_alive() and capture.closed


def test_pipeline_takes_one_or_two():
    from gazelink.commands.common import Fatal
    from gazelink.commands.send import pipeline_stages

    assert pipeline_stages("1") == 1 and pipeline_stages("2") == 2 and pipeline_stages(2) == 2
    for bad in ("0", "3", "two", ""):
        with pytest.raises(Fatal, match="--pipeline: expected 1 or 2"):
            pipeline_stages(bad)
