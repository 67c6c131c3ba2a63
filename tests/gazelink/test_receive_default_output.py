"""`gazelink receive` with no display and no output flag: it says what it writes, and a second
run writes beside the first instead of failing on it."""

import os
import socket
import subprocess
import sys

import cv2


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def receive(cwd) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    port = free_port()  # a sender that is not there: the viewer renders the empty room
    return subprocess.run([sys.executable, "-m", "gazelink", "receive", "--site", "a", "--peer",
                           f"b=tcp://127.0.0.1:{port}", "--duration", "0.5", "--samples", "0"],
                          capture_output=True, text=True, timeout=120, cwd=cwd, env=env)


def test_two_runs_write_two_browser_videos_and_say_where(tmp_path):
    runs = [receive(tmp_path), receive(tmp_path)]
    expected = [os.path.join("gazelink-out", "receive-a.webm"), os.path.join("gazelink-out", "receive-a-2.webm")]
    for run, name in zip(runs, expected, strict=True):
        assert run.returncode == 0, run.stderr
        assert "Traceback" not in run.stderr
        assert f"writing what this viewer sees to {name}" in run.stderr
        cap = cv2.VideoCapture(str(tmp_path / name))
        ok, _ = cap.read()
        cap.release()
        assert ok
