"""The human path in a real window: an X server (Xvfb), llvmpipe GL, key presses sent to the window
through the X server (xdotool, XTEST) as a keyboard would — the display is the edge of the machine."""

import queue
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from gazelink.study.ratings import read_ratings
from tests.support import system
from tests.support.live import clean_env, wait_until

pytestmark = system.skip_unless("Xvfb", "xdotool", "xwd")


def _lines(proc):
    q: queue.Queue[str] = queue.Queue()

    def pump():
        for line in proc.stdout:
            q.put(line.rstrip("\n"))
        q.put(None)

    threading.Thread(target=pump, daemon=True).start()
    return q


def _wait_for(q, text, timeout=60.0):
    end = time.monotonic() + timeout
    seen = []
    while time.monotonic() < end:
        try:
            line = q.get(timeout=max(0.0, end - time.monotonic()))
        except queue.Empty:
            break
        if line is None:
            break
        seen.append(line)
        if text in line:
            return line
    raise AssertionError(f"no {text!r} in the output: {seen}")


def _window(env):
    return subprocess.run(["xdotool", "search", "--sync", "--name", "gazelink study"], env=env, capture_output=True,
                          text=True, timeout=20).stdout.split()[0]


def _key(env, key):
    wid = _window(env)
    subprocess.run(["xdotool", "windowfocus", "--sync", wid], env=env, check=True, timeout=20)
    subprocess.run(["xdotool", "key", key], env=env, check=True, timeout=20)


def _screenshot(env):
    """The window's pixels (r, g, b) as the X server shows them."""
    shot = subprocess.run(["xwd", "-id", _window(env), "-silent"], env=env, capture_output=True, timeout=20).stdout
    f = np.frombuffer(shot[:100], ">u4")
    header, width, height, bpp, stride, ncolors = (int(f[i]) for i in (0, 4, 5, 11, 12, 19))
    start = header + 12 * ncolors
    rows = np.frombuffer(shot[start:start + stride * height], np.uint8).reshape(height, stride)
    px = rows[:, : width * (bpp // 8)].reshape(height, width, bpp // 8)
    return px[..., 2].astype(int), px[..., 1].astype(int), px[..., 0].astype(int)  # r, g, b


def test_a_participant_rates_trials_with_keys_in_a_stereo_window(xvfb, tmp_path):
    env = clean_env(DISPLAY=xvfb)
    out = tmp_path / "P7.csv"
    proc = subprocess.Popen([sys.executable, "-u", "-m", "gazelink", "study", "run", "--participant", "P7",
                             "--conditions", "70cm-35deg", "--offsets=-4,0,6", "--repetitions", "1", "--seed", "3",
                             "--rest", "0.3", "--width", "640", "--height", "360", "--samples", "0", "--stereo", "sbs",
                             "--out", str(out)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path)
    try:
        q = _lines(proc)
        _wait_for(q, "press space")

        def both_views_drawn():
            """The screenshot once both halves show the avatar's face (the window may not have
            drawn its first frame yet when the prompt is printed)."""
            r, g, b = _screenshot(env)
            skin = (r > 150) & (r > b + 50) & (g > 80)
            return (r, g, b) if all(skin[:, h].sum() > 300 for h in (slice(0, 320), slice(320, 640))) else None

        r, g, b = wait_until("the avatar in both views", both_views_drawn, [proc], every_s=0.1)
        assert r.shape == (360, 640)
        for half in (slice(0, 320), slice(320, 640)):  # side by side: one view per eye
            # the grey mark above its head (14.5 cm above its eyes: ~26 px from the top), where the
            # viewer looks between trials
            top = slice(10, 45), slice(half.start + 140, half.start + 180)
            grey = (abs(r[top] - g[top]) < 12) & (abs(g[top] - b[top]) < 14) & (r[top] > 140)
            assert grey.sum() > 30
        _key(env, "7")  # not a rating and not in a trial: ignored
        _key(env, "space")
        keys = {}
        for n, key in enumerate(("5", "2", "4"), 1):
            _wait_for(q, f"trial {n}/3 cue")
            time.sleep(0.25 * n)
            keys[n] = key
            _key(env, key)
            _wait_for(q, f"trial {n}/3 rating {key}")
        _wait_for(q, "done: 3 trials")
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    rows = read_ratings(out)
    assert [r.rating for r in rows] == [5, 2, 4]
    assert {r.participant for r in rows} == {"P7"} and {r.condition for r in rows} == {"70cm-35deg"}
    assert sorted(r.offset_cm for r in rows) == [-4.0, 0.0, 6.0]
    for n, r in enumerate(rows, 1):  # from the cue to the key press, which came ≥ 0.25·n s after it
        assert 0.25 * n <= r.response_time_s < 0.25 * n + 2.0, rows


def test_escape_ends_the_session_keeping_the_trials_done(xvfb, tmp_path):
    env = clean_env(DISPLAY=xvfb)
    out = tmp_path / "P8.csv"
    proc = subprocess.Popen([sys.executable, "-u", "-m", "gazelink", "study", "run", "--participant", "P8",
                             "--conditions", "150cm", "--offsets=-2,2", "--repetitions", "2", "--rest", "0.3",
                             "--width", "480", "--height", "272", "--samples", "0", "--out", str(out)],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        q = _lines(proc)
        _wait_for(q, "press space")
        _key(env, "space")
        _wait_for(q, "trial 1/4 cue")
        _key(env, "KP_3")  # the keypad's digits count too
        _wait_for(q, "trial 1/4 rating 3")
        _key(env, "Escape")
        _wait_for(q, "stopped after 1 of 4 trials")
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    assert [(r.condition, r.rating) for r in read_ratings(out)] == [("150cm", 3)]
