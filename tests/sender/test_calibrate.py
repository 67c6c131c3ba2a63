"""`gazelink calibrate` from a recorded calibration video of our avatar (the closed loop), the profile
it writes used by `gazelink send --profile`, the live mode's window on Xvfb, and bad input."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from gazelink import clips
from sender.calibration import load_profile, load_targets, save_targets, standard_grid
from tests.sender.closed_loop import REST, SITE, layout, layout_file, quiet, render_shots, sim  # noqa: F401

FPS = 30.0


def gazelink(*args, env=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "gazelink", *args], capture_output=True, text=True,
                          timeout=timeout, env=env)


def one_error_line(run):
    assert run.returncode == 2, run.stderr
    assert "Traceback" not in run.stderr, run.stderr
    errors = [line for line in run.stderr.splitlines() if line.startswith("gazelink: error:")]
    assert len(errors) == 1, run.stderr
    return errors[0]


@pytest.fixture(scope="module")
def recording(sim, layout, tmp_path_factory):
    """A calibration video (nine targets, 0.5 s each) and its target list."""
    folder = tmp_path_factory.mktemp("calibration")
    targets = standard_grid(0.60, 0.34, dwell_s=0.5, settle_s=0.2)
    save_targets(folder / "targets.toml", targets)
    shots = clips.calibration_clip(layout.site(SITE), targets, FPS, REST, lighting=quiet())
    video = folder / "calibration.mkv"
    out = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), FPS, (640, 480))
    for frame in render_shots(sim, shots):
        out.write(frame)
    out.release()
    return video, folder / "targets.toml"


def test_calibrate_from_a_recorded_video_writes_a_profile_that_send_uses(recording, layout_file, tmp_path):
    video, targets = recording
    profile = tmp_path / "me.toml"
    report = tmp_path / "report.json"
    run = gazelink("calibrate", "--layout", str(layout_file), "--video", str(video), "--targets", str(targets),
                   "--out", str(profile), "--user", "avatar", "--report", str(report))
    assert run.returncode == 0, run.stderr
    assert f"wrote {profile}" in run.stdout
    p = load_profile(profile)
    assert p.user == "avatar" and p.correction.n_points == 9
    assert abs(p.viewer_distance - REST[2]) < 0.06  # measured from the head pose
    r = json.loads(report.read_text())
    assert r["targets_used"] == 9 and r["frames_without_gaze"] == 0
    # the fit pulls the nine estimates onto their targets
    assert np.median(r["error_after_deg"]) < 0.6 * np.median(r["error_before_deg"])
    send = gazelink("send", "--site", SITE, "--layout", str(layout_file), "--video", str(video), "--fast",
                    "--profile", str(profile), "--bind", "tcp://127.0.0.1:0", "--clock-bind", "tcp://127.0.0.1:0",
                    "--stats", str(tmp_path / "stats.json"))
    assert send.returncode == 0, send.stderr
    assert f"profile={profile}" in send.stderr
    stats = json.loads((tmp_path / "stats.json").read_text())
    assert stats["frames"] == 9 * 15 and stats["lost_frames"] == 0


def test_write_targets_gives_the_standard_nine(tmp_path):
    path = tmp_path / "t.toml"
    run = gazelink("calibrate", "--write-targets", str(path), "--dwell", "1.5")
    assert run.returncode == 0, run.stderr
    t = load_targets(path)
    assert len(t.targets) == 9 and t.targets[-1].end_s == pytest.approx(13.5)


def test_bad_calibration_input_is_one_line_each(recording, tmp_path):
    video, targets = recording
    assert "--targets" in one_error_line(gazelink("calibrate", "--video", str(video), "--out", str(tmp_path / "p")))
    assert "--camera" in one_error_line(gazelink("calibrate", "--out", str(tmp_path / "p")))
    existing = tmp_path / "exists.toml"
    existing.write_text("")
    assert "exists" in one_error_line(gazelink("calibrate", "--video", str(video), "--targets", str(targets),
                                               "--out", str(existing)))
    broken = tmp_path / "broken_targets.toml"
    broken.write_text('format = "gazelink-targets"\nversion = 1\ndisplay_width = 0.6\n')
    assert "broken_targets.toml" in one_error_line(gazelink("calibrate", "--video", str(video), "--targets",
                                                            str(broken), "--out", str(tmp_path / "p")))
    line = one_error_line(gazelink("send", "--video", str(video), "--profile", str(tmp_path / "none.toml")))
    assert "none.toml" in line


@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="Xvfb not installed (apt-get install xvfb)")
def test_live_calibration_shows_targets_in_a_window(recording, layout_file, tmp_path):
    """The live mode on a real X server: a window, the camera (a video file given as the device),
    a profile at the end. The video's gaze does not follow these targets' timing, so only the
    mechanics are checked, not the fit."""
    recorded, _ = recording
    video = tmp_path / "camera.mkv"  # the recording three times over: a camera that outlasts the targets
    frames = []
    cap = cv2.VideoCapture(str(recorded))
    while (got := cap.read())[0]:
        frames.append(got[1])
    cap.release()
    out = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"FFV1"), FPS, (640, 480))
    for frame in frames * 3:
        out.write(frame)
    out.release()
    display = f":{140 + os.getpid() % 50}"
    xvfb = subprocess.Popen(["Xvfb", display, "-screen", "0", "800x600x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(100):
            if os.path.exists(f"/tmp/.X11-unix/X{display[1:]}"):
                break
            time.sleep(0.05)
        env = os.environ | {"DISPLAY": display}
        env.pop("WAYLAND_DISPLAY", None)
        profile = tmp_path / "live.toml"
        run = gazelink("calibrate", "--layout", str(layout_file), "--camera", str(video), "--out", str(profile),
                       "--dwell", "0.3", "--settle", "0.0", "--window-size", "320x180", env=env)
    finally:
        xvfb.terminate()
        xvfb.wait(timeout=10)
    if run.returncode == 2:  # too few frames per target on a slow machine: a clear line, no traceback
        assert "targets had enough gaze samples" in one_error_line(run)
        return
    assert run.returncode == 0, run.stderr
    assert load_profile(profile).correction.n_points >= 3
