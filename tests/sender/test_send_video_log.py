"""`gazelink send --record-video`: the frames the estimator saw, logged losslessly with their
capture times, replay through `--video` on exactly that timeline."""

import cv2
import numpy as np

from gazelink.sender.video_log import VideoLog, frames_path, load_frame_times
from tests.support import live
from tests.support.ports import ANY

MS = 1_000_000


def frames():
    rng = np.random.default_rng(3)
    return [rng.integers(0, 255, (480, 640, 3), dtype=np.uint8) for _ in range(12)]


def send(*args):
    run = live.run("send", "--site", "a", "--fast", "--bind", ANY, "--clock-bind", ANY, *args)
    assert run.returncode == 0 and "Traceback" not in run.stderr, run.stderr
    return run


def test_logged_camera_frames_are_exact_and_replay_in_their_own_timing(tmp_path):
    source = tmp_path / "camera.mkv"
    log = VideoLog(source, 640, 480, 30.0)
    jitter = [0, 31, 70, 99, 135, 166, 199, 240, 266, 300, 333, 371]  # a camera's uneven ms
    for f, t in zip(frames(), jitter, strict=True):
        log.write(f, 9_000 * MS + t * MS)
    log.close()
    logged = tmp_path / "again.mkv"
    send("--video", str(source), "--record-video", str(logged))
    times = load_frame_times(logged)
    assert len(times) == 12
    assert [round((t - times[0]) / MS) for t in times] == jitter  # the source's own timeline
    cap = cv2.VideoCapture(str(logged))
    for original in frames():
        ok, got = cap.read()
        assert ok and np.array_equal(got, original)  # lossless: what the estimator saw
    cap.release()
    run = live.run("send", "--site", "a", "--fast", "--video", str(source), "--record-video", str(logged),
                   "--bind", ANY)
    assert run.returncode == 2 and "--force" in run.stderr and frames_path(logged).exists()
