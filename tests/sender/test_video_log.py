import numpy as np
import pytest

from gazelink.sender.capture import VideoCapture
from gazelink.sender.video_log import VideoLog, VideoLogError, frames_path, load_frame_times

MS = 1_000_000


def frame(i):
    img = np.zeros((48, 64, 3), np.uint8)
    img[:, : 4 * (i + 1)] = (10 * i, 200, 255 - 10 * i)
    return img


def test_logged_video_replays_bit_exact_with_its_capture_times(tmp_path):
    path = tmp_path / "cam.mkv"
    log = VideoLog(path, 64, 48, 30.0)
    times = [5_000 * MS + t for t in (0, 33 * MS, 70 * MS, 100 * MS, 141 * MS)]  # jittery camera
    for i, t in enumerate(times):
        log.write(frame(i), t)
    log.close()
    assert load_frame_times(path) == times
    cap = VideoCapture(path, realtime=False, start_ns=0)
    got = [cap.read() for _ in range(5)]
    assert cap.read() is None
    assert [g.t_ns if hasattr(g, "t_ns") else g[1] for g in got] == [t - times[0] for t in times]
    for i, g in enumerate(got):
        assert np.array_equal(g[0], frame(i))  # FFV1 is lossless


def test_never_overwrites_and_damaged_lists_are_named(tmp_path):
    path = tmp_path / "cam.mkv"
    VideoLog(path, 64, 48, 30.0).close()
    with pytest.raises(FileExistsError, match="--force"):
        VideoLog(path, 64, 48, 30.0)
    frames_path(path).write_text("gazelink-frames 1\n0 100\n1 50\n2 200\n")
    with pytest.raises(VideoLogError, match="line 3: frame 1 out of order"):
        load_frame_times(path)
    frames_path(path).write_text("gazelink-frames 1\n0 100\n1 200\n2 3")  # last line cut short by a crash
    assert load_frame_times(path) == [100, 200]
    frames_path(path).write_text("something else\n")
    with pytest.raises(VideoLogError, match="line 1"):
        load_frame_times(path)
