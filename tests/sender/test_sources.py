"""The live source's pacing: the iris model's warm-up just before each frame is expected.

The camera is the edge of the machine, so it is a fake on an injected clock, handing over real
frames; the estimator and its models are real."""

from __future__ import annotations

import numpy as np
import pytest

from gazelink.sender.capture import Captured, VideoCapture
from gazelink.sender.estimator import GazeEstimator
from gazelink.sender.landmarks import Landmarker, LandmarkConfig
from gazelink.sender.sources import EstimatorSource
from tests.sender.closed_loop import CAMERA, SITE, CountingIris, landmarker, layout  # noqa: F401

MS = 1_000_000
PERIOD = round(1e9 / 30)
LEAD = 4 * MS
GREY = np.full((480, 640, 3), 90, np.uint8)


class Clock:
    def __init__(self, t: int = 10**12) -> None:
        self.t = t

    def __call__(self) -> int:
        return self.t


class FakeCamera:
    """A webcam at `interval_ns` (claiming 30 fps): `read` blocks until the next frame is
    exposed (the clock moves there) and stamps it then, as CameraCapture does."""

    width, height, fps = 640, 480, 30.0

    def __init__(self, clock: Clock, interval_ns: int = PERIOD) -> None:
        self.clock, self.interval = clock, interval_ns
        self.next = clock.t

    def read(self) -> Captured:
        self.clock.t = max(self.clock.t, self.next)
        self.next = self.clock.t + self.interval
        return Captured(GREY, self.clock.t)

    def close(self) -> None:
        pass


@pytest.fixture()
def counted(landmarker):  # noqa: F811
    iris = CountingIris(landmarker.iris._model)
    lm = Landmarker(landmarker.detector, landmarker.mesh, iris, landmarker.config)
    return lm, iris


def test_a_warm_up_runs_the_iris_model_as_a_frames_two_eyes_do(counted):
    lm, iris = counted
    lm.warm_up()
    # once on every lane, or both eyes as one batch of two where one lane runs them so
    assert iris.warm_up_inputs == (2 if iris.pairs else iris.lanes)
    assert iris.runs == iris.warm_up_inputs
    off = Landmarker(lm.detector, lm.mesh, lm.iris, LandmarkConfig(iris=False))
    off.warm_up()
    assert iris.runs == iris.warm_up_inputs  # the iris model off: nothing to wake


def test_the_camera_source_warms_up_just_before_each_expected_frame(counted, layout):  # noqa: F811
    lm, iris = counted
    clock = Clock()
    src = EstimatorSource(FakeCamera(clock), GazeEstimator(lm, CAMERA, layout, SITE), clock, warm_up_ns=LEAD)
    assert src.next_time() == clock.t  # no frame yet: nothing to expect, read at once
    first = clock.t
    src.take(clock.t)
    assert src.warm_ups == 0 and src.frames == 1
    for k in range(1, 4):
        due = src.next_time()
        assert due == first + k * PERIOD - LEAD
        clock.t = due
        before = iris.runs
        got = src.take(clock.t)
        assert src.warm_ups == k and iris.runs == before + iris.warm_up_inputs  # no face: the warm-up's runs only
        assert got[0].capture_ns == first + k * PERIOD  # the frame itself, stamped when it came
    # called once the frame is already due (a slow loop): no warm-up, straight to the frame
    clock.t = src.expected_ns()
    src.take(clock.t)
    assert src.warm_ups == 3


def test_a_camera_faster_than_it_claims_is_warmed_up_for_its_measured_period(counted, layout):  # noqa: F811
    lm, _ = counted
    clock = Clock()
    src = EstimatorSource(FakeCamera(clock, interval_ns=PERIOD // 2), GazeEstimator(lm, CAMERA, layout, SITE),
                          clock, warm_up_ns=LEAD)
    src.take(clock.t)
    first = clock.t
    assert src.next_time() == first + PERIOD - LEAD  # one frame: only the claimed 30 fps to go by
    src.take(clock.t)  # the second frame came half a period later
    assert src.next_time() == first + 2 * (PERIOD // 2) - LEAD  # measured now: 60 fps


def test_without_warm_up_a_camera_is_read_at_once(counted, layout):  # noqa: F811
    lm, iris = counted
    clock = Clock()
    src = EstimatorSource(FakeCamera(clock), GazeEstimator(lm, CAMERA, layout, SITE), clock)
    for _ in range(3):
        assert src.next_time() == clock.t
        src.take(clock.t)
    assert src.warm_ups == 0
    with pytest.raises(ValueError, match="warm-up"):
        EstimatorSource(FakeCamera(clock), GazeEstimator(lm, CAMERA, layout, SITE), clock, warm_up_ns=-1)


def test_a_real_time_video_warms_up_before_each_frame_is_due_and_a_fast_one_never(counted, layout,  # noqa: F811
                                                                                   tmp_path):
    import cv2

    lm, _ = counted
    path = tmp_path / "grey.mkv"
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (640, 480))
    for _ in range(4):
        out.write(GREY)
    out.release()
    clock = Clock()

    def sleep(seconds: float) -> None:
        clock.t += round(seconds * 1e9)

    video = VideoCapture(path, realtime=True, clock=clock, sleep=sleep)
    src = EstimatorSource(video, GazeEstimator(lm, CAMERA, layout, SITE), clock, warm_up_ns=LEAD)
    start = clock.t
    for k in range(4):
        frame_due = start + round(k * 1e9 / 30)
        due = src.next_time()
        assert due == frame_due - LEAD
        clock.t = max(clock.t, due)
        if k:  # the warm-up is a step of its own; then the loop waits (answering probes) for the frame
            assert src.take(clock.t) == [] and src.next_time() == frame_due
            clock.t = frame_due
        got = src.take(clock.t)
        assert got[0].capture_ns == frame_due
    assert src.warm_ups == 3  # none before the first frame: it is due at once
    fast = EstimatorSource(VideoCapture(path, realtime=False, clock=clock), GazeEstimator(lm, CAMERA, layout, SITE),
                           clock, warm_up_ns=LEAD)
    for _ in range(4):
        assert fast.next_time() == clock.t
        fast.take(clock.t)
    assert fast.warm_ups == 0
