"""Video and PNG outputs: real files written by OpenCV's encoders and read back."""

import subprocess
import sys

import cv2
import numpy as np
import pytest

from gazelink.receiver.outputs import OutputError, PngSink, VideoSink, unused_path, video_codec


def frame(i: int, w: int = 160, h: int = 96) -> np.ndarray:
    """A moving, coloured disc on a grey ramp: something an encoder cannot reduce to nothing."""
    img = np.tile(np.linspace(40, 200, w, dtype=np.uint8)[None, :, None], (h, 1, 3))
    cv2.circle(img, (20 + 6 * i, h // 2), 14, (230, 60, 20), -1)
    return img


def read_all(path) -> tuple[str, list[np.ndarray]]:
    cap = cv2.VideoCapture(str(path))
    fourcc = int(cap.get(cv2.CAP_PROP_FOURCC)).to_bytes(4, "little").decode(errors="replace")
    frames = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        frames.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    cap.release()
    return fourcc, frames


def write(path, n=12):
    sink = VideoSink(path, 160, 96, 30.0)
    for i in range(n):
        sink.write(frame(i))
    sink.close()
    assert sink.frames == n


def test_webm_is_vp9_and_close_to_what_was_drawn(tmp_path):
    write(tmp_path / "v.webm")
    fourcc, got = read_all(tmp_path / "v.webm")
    assert fourcc.upper().startswith("VP9")  # VP90, as OpenCV names it
    assert len(got) == 12
    for i, g in enumerate(got):
        assert np.abs(g.astype(int) - frame(i)).mean() < 6  # lossy, but the picture survives


def test_webm_takes_odd_sizes_and_fractional_rates(tmp_path):
    sink = VideoSink(tmp_path / "odd.webm", 161, 97, 29.97)
    for i in range(30):
        sink.write(np.ascontiguousarray(np.pad(frame(i), ((0, 1), (0, 1), (0, 0)), mode="edge")))
    sink.close()
    cap = cv2.VideoCapture(str(tmp_path / "odd.webm"))
    ok, img = cap.read()
    assert ok and img.shape == (97, 161, 3)
    assert abs(cap.get(cv2.CAP_PROP_FPS) - 29.97) < 0.01
    cap.release()


def test_mkv_is_lossless_ffv1(tmp_path):
    write(tmp_path / "v.mkv")
    fourcc, got = read_all(tmp_path / "v.mkv")
    assert fourcc.upper() == "FFV1"
    assert len(got) == 12
    assert all(np.array_equal(g, frame(i)) for i, g in enumerate(got))


def test_unknown_suffix_names_the_ones_there_are(tmp_path):
    with pytest.raises(OutputError, match=r"\.avi.*\.webm.*\.mkv.*\.mp4"):
        VideoSink(tmp_path / "v.avi", 160, 96, 30.0)
    assert not (tmp_path / "v.avi").exists()
    assert video_codec("X.WEBM")[0] == "VP9"


def test_opening_a_webm_prints_nothing(tmp_path):
    """A newcomer's terminal stays clean: neither FFmpeg nor libvpx says anything on the way."""
    code = ("import sys; from gazelink.receiver.outputs import VideoSink; import numpy as np\n"
            f"s = VideoSink({str(tmp_path / 'q.webm')!r}, 64, 48, 30.0)\n"
            "s.write(np.zeros((48, 64, 3), np.uint8)); s.close()\n"
            "print('after', file=sys.stderr)\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert run.stderr == "after\n"
    assert (tmp_path / "q.webm").stat().st_size > 0


def test_png_sink_numbers_its_frames(tmp_path):
    sink = PngSink(tmp_path / "f")
    for i in range(3):
        sink.write(frame(i))
    sink.close()
    names = sorted(p.name for p in (tmp_path / "f").iterdir())
    assert names == ["frame-000000.png", "frame-000001.png", "frame-000002.png"]
    back = cv2.cvtColor(cv2.imread(str(tmp_path / "f" / names[2])), cv2.COLOR_BGR2RGB)
    assert np.array_equal(back, frame(2))


def test_unused_path_never_returns_a_file_that_is_there(tmp_path):
    first = tmp_path / "receive-b.webm"
    assert unused_path(first) == first
    first.write_bytes(b"1")
    second = unused_path(first)
    assert second == tmp_path / "receive-b-2.webm"
    second.write_bytes(b"2")
    assert unused_path(first) == tmp_path / "receive-b-3.webm"
