"""The live window, on a real X server (Xvfb) with llvmpipe: the window is the display edge.
Ports come from the OS; each wait is on what the processes did (a frame published, a picture on
the screen), never a fixed sleep."""

import json
from collections.abc import Callable
import subprocess
import sys

import numpy as np
import pytest

from tests.support import system
from tests.support.live import clean_env, gazelink, listening, stop, wait_for_state, wait_until
from tests.support.ports import ANY

pytestmark = system.skip_unless("Xvfb")


def test_receive_opens_a_window_when_a_display_is_there(xvfb, tmp_path, vacant):
    stats = tmp_path / "stats.json"
    run = subprocess.run([sys.executable, "-m", "gazelink", "receive", "--site", "a", "--peer",
                          f"b={vacant.endpoint()}", "--duration", "1.5", "--stats", str(stats), "--samples", "0"],
                         env=clean_env(DISPLAY=xvfb), capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert "window=True" in run.stderr
    assert not (tmp_path / "gazelink-out").exists()  # no files when the window is the output
    # the window draws at the tick rate whether or not anyone sends; llvmpipe keeps up at 320x180
    assert json.loads(stats.read_text())["frames"] >= 30


def test_on_arrival_a_window_draws_each_gaze_sample_as_it_comes(xvfb, tmp_path):
    env = clean_env(DISPLAY=xvfb)
    sender, bound = listening("send", "--site", "b", "--bind", ANY, "--rate", "30", ready_file=tmp_path / "b.json",
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    bind = bound["publish"]  # its clock on the next port, where the receiver dials it
    runs = {}
    try:
        wait_for_state(bind, "b", [sender])  # it is sending before either receiver starts
        for mode in ([], ["--on-arrival"]):
            stats = tmp_path / f"stats{len(mode)}.json"
            run = subprocess.run([sys.executable, "-m", "gazelink", "receive", "--site", "a", "--peer", f"b={bind}",
                                  "--duration", "3", "--fps", "5", "--samples", "0", "--width", "160",
                                  "--height", "90", "--stats", str(stats), *mode],
                                 env=env, capture_output=True, text=True, timeout=120, cwd=tmp_path)
            assert run.returncode == 0, run.stderr
            runs[bool(mode)] = json.loads(stats.read_text())
    finally:
        assert stop(sender) == 0
    ticked, arriving = runs[False], runs[True]
    assert ticked["rendered_on_arrival"] == 0 and ticked["rendered"] <= 16  # 5 frames a second, 3 s
    # samples at 30 Hz: a frame is drawn for most samples as they arrive (however many a loaded
    # machine let through), far more than the 5 ticks a second, and the ticks do not pile up
    samples = arriving["received"]["gaze"]
    assert samples >= 20, arriving
    assert arriving["rendered_on_arrival"] >= samples // 2 and arriving["rendered"] >= arriving["rendered_on_arrival"]
    assert arriving["rendered"] - arriving["rendered_on_arrival"] <= 16


def skin_pixels(shot: bytes) -> int:
    """Pixels of the avatar's skin in an `xwd -root` screenshot."""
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
    return int(((r > 150) & (r > b + 50) & (g > 80)).sum())


def test_window_shows_the_rendered_frame(xvfb, tmp_path):
    """Screenshot the X server while a receiver draws, until the avatar's skin is in it."""
    system.require("xwd")
    env = clean_env(DISPLAY=xvfb)
    sender, bound = listening("send", "--site", "b", "--bind", ANY, ready_file=tmp_path / "b.json", env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    bind = bound["publish"]
    receiver = gazelink("receive", "--site", "a", "--peer", f"b={bind}", "--samples", "0", "--width", "320",
                        "--height", "180", env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        wait_for_state(bind, "b", [sender])

        def face_on_screen() -> int | None:
            shot = subprocess.run(["xwd", "-root", "-silent"], env=env, capture_output=True, timeout=60).stdout
            n = skin_pixels(shot)
            return n if n > 200 else None

        assert wait_until("the avatar's face in the window", face_on_screen, [receiver, sender], every_s=0.2) > 200
    finally:
        code = stop(receiver)
        stop(sender)
    assert code == 0, receiver.stderr.read().decode()


def test_full_screen_window_takes_the_monitor(xvfb):
    code = ("from gazelink.receiver.window import Window; import glfw\n"
            "w = Window(800, 600, 't', fullscreen=True)\n"
            "print(glfw.get_window_monitor(w._win) is not None, glfw.get_framebuffer_size(w._win))\n"
            "w.close()\n")
    run = subprocess.run([sys.executable, "-c", code], env=clean_env(DISPLAY=xvfb),
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.split()[0] == "True" and "800" in run.stdout


def screen_rgb(shot: bytes) -> np.ndarray:
    """An `xwd` screenshot as (H, W, 3) RGB."""
    fields = np.frombuffer(shot[:100], ">u4")
    header_size, width, height = int(fields[0]), int(fields[4]), int(fields[5])
    bpp, stride, ncolors = int(fields[11]), int(fields[12]), int(fields[19])
    start = header_size + 12 * ncolors
    rows = np.frombuffer(shot[start:start + stride * height], np.uint8).reshape(height, stride)
    pixels = rows[:, : width * (bpp // 8)].reshape(height, width, bpp // 8)
    return pixels[..., 2::-1].astype(int)  # BGRX -> RGB


def test_the_window_shows_the_status_overlay_and_its_keys_toggle_it_cycle_stereo_and_quit(xvfb, tmp_path, vacant):
    """A real receive window dialling a site that is not there: the overlay's panel is in the
    corner where the overlay module lays it out (and not a pixel elsewhere changes when o hides
    or shows it); s changes the picture; q ends the command cleanly. Keys come from xdotool."""
    from gazelink.receiver.keys import hint
    from gazelink.receiver.loop import LOOP_KEYS
    from gazelink.receiver.overlay import overlay_lines, rasterise
    from gazelink.receiver.status import PeerStatus, SiteStatus

    system.require("xwd")
    system.require("xdotool")
    env = clean_env(DISPLAY=xvfb)
    w, h = 320, 180
    receiver = gazelink("receive", "--site", "a", "--peer", f"b={vacant.endpoint()}", "--samples", "0",
                        "--width", str(w), "--height", str(h), env=env, cwd=tmp_path,
                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    # the panel's place: its size comes from the line count and the longest line (the keys')
    b_away = PeerStatus("b", "Site B", "reconnecting", retry_in_s=0.9)
    panel = rasterise(overlay_lines(SiteStatus("a", "Site A", (b_away,)), hint(LOOP_KEYS)), w, h)
    box = np.zeros((h, w), bool)
    box[panel.y:panel.y + panel.rgba.shape[0], panel.x:panel.x + panel.rgba.shape[1]] = True

    def xdo(*args: str) -> str:
        return subprocess.run(["xdotool", *args], env=env, capture_output=True, text=True, timeout=60).stdout

    try:
        win = wait_until("the receive window", lambda: xdo("search", "--name", "gazelink").split()[:1] or None,
                         [receiver])[0]

        def shot() -> np.ndarray | None:
            got = subprocess.run(["xwd", "-id", win, "-silent"], env=env, capture_output=True, timeout=60).stdout
            return screen_rgb(got) if got else None  # nothing until the window is mapped

        def drawn_with_panel() -> np.ndarray | None:
            s = shot()  # the room drawn, the panel darker than it over most of the box
            ok = s is not None and s.shape == (h, w, 3) and s[~box].mean() > 50 and s[box].mean() < s[~box].mean() - 20
            return s if ok else None

        def press(key: str, changed: Callable[[np.ndarray], bool]) -> np.ndarray:
            xdo("windowfocus", "--sync", win)
            xdo("key", key)
            def after() -> np.ndarray | None:
                s = shot()
                return s if s is not None and changed(s) else None

            return wait_until(f"the window after {key}", after, [receiver], every_s=0.1)

        on = wait_until("the overlay in the window", drawn_with_panel, [receiver], every_s=0.1)
        # the panel gone (not merely its countdown worded anew): the box as bright as the room
        off = press("o", lambda s: s[box].mean() > on[box].mean() + 20)
        assert np.array_equal(off[~box], on[~box])  # nothing outside the panel's place changed
        changed = (off != on).any(axis=2)[box]
        assert changed.mean() > 0.5 and off[box].mean() > on[box].mean() + 20  # its shade and text gone
        again = press("o", lambda s: s[box].mean() < s[~box].mean() - 20)
        assert np.array_equal(again[~box], off[~box])
        press("s", lambda s: not np.array_equal(s[~box], again[~box]))  # mono -> the next mode
        xdo("windowfocus", "--sync", win)
        xdo("key", "q")
        assert receiver.wait(timeout=120) == 0, receiver.stderr.read().decode()
    finally:
        stop(receiver)


def test_a_join_window_shows_the_panel_with_its_keys_and_c_and_q_reach_the_site(xvfb, tmp_path, vacant):
    """`gazelink join` in a window (a synthetic participant; the other site is not there): the
    panel with join's keys (c included) is in the corner; c reaches the site's calibration (which
    says a synthetic source has nothing to calibrate); q ends the command cleanly."""
    from gazelink.receiver.overlay import overlay_lines, rasterise
    from gazelink.receiver.status import PeerStatus, SiteStatus

    system.require("xwd")
    system.require("xdotool")
    env = clean_env(DISPLAY=xvfb)
    w, h = 320, 180
    site = gazelink("join", "--site", "a", "--listen", ANY, "--peer", f"b={vacant.endpoint()}", "--synthetic",
                    "--samples", "0", "--width", str(w), "--height", str(h), env=env, cwd=tmp_path,
                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    status = SiteStatus("a", "Site A", (PeerStatus("b", "Site B", "reconnecting", retry_in_s=0.9),), "tracking")
    panel = rasterise(overlay_lines(status), w, h)  # join's keys line: all of them
    box = np.zeros((h, w), bool)
    box[panel.y:panel.y + panel.rgba.shape[0], panel.x:panel.x + panel.rgba.shape[1]] = True

    def xdo(*args: str) -> str:
        return subprocess.run(["xdotool", *args], env=env, capture_output=True, text=True, timeout=60).stdout

    try:
        win = wait_until("the join window", lambda: xdo("search", "--name", "gazelink").split()[:1] or None,
                         [site])[0]

        def with_panel() -> np.ndarray | None:
            got = subprocess.run(["xwd", "-id", win, "-silent"], env=env, capture_output=True, timeout=60).stdout
            s = screen_rgb(got) if got else None
            ok = s is not None and s.shape == (h, w, 3) and s[~box].mean() > 50 and s[box].mean() < s[~box].mean() - 20
            return s if ok else None

        shot = wait_until("the panel in the join window", with_panel, [site], every_s=0.1)
        # the panel's right edge: dark inside the box, the room just beyond it on the panel's rows
        rows = slice(panel.y, panel.y + panel.rgba.shape[0])
        right = panel.x + panel.rgba.shape[1]
        assert shot[rows, right - 4:right].mean() < shot[rows, right + 1:right + 5].mean() - 20
        xdo("windowfocus", "--sync", win)
        xdo("key", "c")
        xdo("key", "q")
        assert site.wait(timeout=120) == 0
        said = site.stderr.read().decode()
        assert "calibrate: this source has no gaze estimator" in said, said
    finally:
        stop(site)
