"""The live window, on a real X server (Xvfb) with llvmpipe: the window is the display edge."""

import os
import subprocess
import sys
import time

import pytest

from tests.support import system

pytestmark = system.skip_unless("Xvfb")


def test_receive_opens_a_window_when_a_display_is_there(xvfb, tmp_path):
    env = os.environ | {"DISPLAY": xvfb}
    env.pop("WAYLAND_DISPLAY", None)
    stats = tmp_path / "stats.json"
    run = subprocess.run([sys.executable, "-m", "gazelink", "receive", "--site", "a", "--peer",
                          "b=tcp://127.0.0.1:5999", "--duration", "1.5", "--stats", str(stats), "--samples", "0"],
                         env=env, capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert "window=True" in run.stderr
    assert not (tmp_path / "gazelink-out").exists()  # no files when the window is the output
    import json

    assert json.loads(stats.read_text())["frames"] >= 30


def test_on_arrival_a_window_draws_each_gaze_sample_as_it_comes(xvfb, tmp_path):
    import json

    env = os.environ | {"DISPLAY": xvfb}
    env.pop("WAYLAND_DISPLAY", None)
    sender = subprocess.Popen([sys.executable, "-m", "gazelink", "send", "--site", "b", "--bind",
                               "tcp://127.0.0.1:5995", "--rate", "30", "--duration", "6"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runs = {}
    try:
        for mode in ([], ["--on-arrival"]):
            stats = tmp_path / f"stats{len(mode)}.json"
            run = subprocess.run([sys.executable, "-m", "gazelink", "receive", "--site", "a", "--peer",
                                  "b=tcp://127.0.0.1:5995", "--duration", "2", "--fps", "5", "--samples", "0",
                                  "--width", "160", "--height", "90", "--stats", str(stats), *mode],
                                 env=env, capture_output=True, text=True, timeout=60, cwd=tmp_path)
            assert run.returncode == 0, run.stderr
            runs[bool(mode)] = json.loads(stats.read_text())
    finally:
        sender.wait(timeout=30)
    ticked, arriving = runs[False], runs[True]
    assert ticked["rendered_on_arrival"] == 0 and ticked["rendered"] <= 11  # 5 frames a second, 2 s
    # samples at 30 Hz: most frames are drawn as one arrives, far more than the 5 ticks a second
    assert arriving["rendered_on_arrival"] >= 30 and arriving["rendered"] >= arriving["rendered_on_arrival"]
    assert arriving["rendered"] - arriving["rendered_on_arrival"] <= 11  # and the ticks between do not pile up


def test_window_shows_the_rendered_frame(xvfb, tmp_path):
    """Screenshot the X server while a receiver draws, and find the avatar's skin in it."""
    system.require("xwd")
    env = os.environ | {"DISPLAY": xvfb}
    sender = subprocess.Popen([sys.executable, "-m", "gazelink", "send", "--site", "b", "--bind",
                               "tcp://127.0.0.1:5997", "--duration", "6"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    proc = subprocess.Popen([sys.executable, "-m", "gazelink", "receive", "--site", "a", "--peer",
                             "b=tcp://127.0.0.1:5997", "--duration", "4", "--samples", "0", "--width", "320",
                             "--height", "180"], env=env, cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(3.0)
    shot = subprocess.run(["xwd", "-root", "-silent"], env=env, capture_output=True, timeout=20).stdout
    proc.wait(timeout=30)
    sender.wait(timeout=30)
    assert proc.returncode == 0
    import numpy as np

    # XWD: a big-endian header (bits_per_pixel is field 11, bytes_per_line field 12), colormap,
    # then the pixels (BGRX on little-endian X servers)
    fields = np.frombuffer(shot[:100], ">u4")
    header_size, width, height = int(fields[0]), int(fields[4]), int(fields[5])
    bpp, stride, ncolors = int(fields[11]), int(fields[12]), int(fields[19])
    assert bpp in (24, 32)
    start = header_size + 12 * ncolors
    rows = np.frombuffer(shot[start:start + stride * height], np.uint8).reshape(height, stride)
    pixels = rows[:, : width * (bpp // 8)].reshape(height, width, bpp // 8)
    b, g, r = (pixels[..., i].astype(int) for i in range(3))
    skin = (r > 150) & (r > b + 50) & (g > 80)
    assert skin.sum() > 200


def test_full_screen_window_takes_the_monitor(xvfb):
    code = ("from receiver.window import Window; import glfw\n"
            "w = Window(800, 600, 't', fullscreen=True)\n"
            "print(glfw.get_window_monitor(w._win) is not None, glfw.get_framebuffer_size(w._win))\n"
            "w.close()\n")
    run = subprocess.run([sys.executable, "-c", code], env=os.environ | {"DISPLAY": xvfb},
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split()[0] == "True" and "800" in run.stdout
