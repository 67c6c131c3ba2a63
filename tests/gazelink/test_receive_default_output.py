"""`gazelink receive` with no display and no output flag: it says what it writes, and a second
run writes beside the first instead of failing on it."""

import os

import cv2

from tests.support import live


def receive(cwd, peer: str):
    env = {k: v for k, v in live.clean_env().items() if k != "DISPLAY"}
    # a sender that is not there (a port held, never listening): the viewer renders the empty room
    return live.run("receive", "--site", "a", "--peer", f"b={peer}", "--duration", "0.5", "--samples", "0",
                    cwd=cwd, env=env)


def test_two_runs_write_two_browser_videos_and_say_where(tmp_path, vacant):
    peer = vacant.endpoint()
    runs = [receive(tmp_path, peer), receive(tmp_path, peer)]
    expected = [os.path.join("gazelink-out", "receive-a.webm"), os.path.join("gazelink-out", "receive-a-2.webm")]
    for run, name in zip(runs, expected, strict=True):
        assert run.returncode == 0, run.stderr
        assert "Traceback" not in run.stderr
        assert f"writing what this viewer sees to {name}" in run.stderr
        cap = cv2.VideoCapture(str(tmp_path / name))
        ok, _ = cap.read()
        cap.release()
        assert ok
