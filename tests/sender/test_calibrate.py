"""`gazelink calibrate` from a recorded calibration video of our avatar (the closed loop), the profile
it writes used by `gazelink send --profile`, the live mode's window on Xvfb, and bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from tests.support import clips
from gazelink.sender.calibration import load_profile, load_targets, save_targets, standard_grid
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
    with_poses = tmp_path / "poses.toml"
    run = gazelink("calibrate", "--write-targets", str(with_poses), "--poses", "left,right,near,far")
    assert run.returncode == 0, run.stderr
    t = load_targets(with_poses)
    assert len(t.targets) == 29 and t.poses() == ("", "left", "right", "near", "far")
    bad = gazelink("calibrate", "--write-targets", str(tmp_path / "bad.toml"), "--poses", "x" * 40)
    assert "--poses" in one_error_line(bad) and not (tmp_path / "bad.toml").exists()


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


def test_live_calibration_shows_targets_in_a_window(recording, layout_file, tmp_path, xvfb):
    """The live mode on a real X server: a window, the camera (a video file given as the device,
    read as fast as the loop asks, as a webcam that always has a frame), a profile at the end. The
    video's gaze does not follow these targets' timing, so only the mechanics are checked, not the
    fit. Each target is shown 0.8 s: even a loop slowed to 7 frames a second by a loaded machine
    gets the 5 samples a target needs, and the video (1620 frames) outlasts the 7.2 s of targets
    at up to 225 frames a second."""
    recorded, _ = recording
    video = tmp_path / "camera.avi"  # the recording twelve times over
    frames = []
    cap = cv2.VideoCapture(str(recorded))
    while (got := cap.read())[0]:
        frames.append(got[1])
    cap.release()
    out = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), FPS, (640, 480))
    for frame in frames * 12:
        out.write(frame)
    out.release()
    env = os.environ | {"DISPLAY": xvfb}
    env.pop("WAYLAND_DISPLAY", None)
    profile = tmp_path / "live.toml"
    run = gazelink("calibrate", "--layout", str(layout_file), "--camera", str(video), "--out", str(profile),
                   "--dwell", "0.8", "--settle", "0.0", "--window-size", "320x180", env=env)
    assert run.returncode == 0, run.stderr
    assert load_profile(profile).correction.n_points >= 3


def test_each_further_pose_gets_its_own_correction_at_the_pose_measured():
    """fit_profile on samples of a user whose estimate is off by a different offset in each head
    pose: the rest pose's correction, and one per further pose at its measured distance and yaw."""
    from types import SimpleNamespace

    from gazelink.commands.calibrate import Collector, fit_profile
    from gazelink.sender.calibration import with_poses

    targets = with_poses(standard_grid(0.60, 0.34, dwell_s=0.5, settle_s=0.1), ("left", "far"), pause_s=0.3)
    from gazelink.protocol.layout import load_layout

    site = load_layout().site(SITE)
    poses = {"": ((0.65, 0.0), (0.01, -0.005)), "left": ((0.66, 24.0), (-0.03, 0.0)), "far": ((1.0, 0.0), (0.0, 0.03))}
    samples = Collector()
    for i in range(int(max(t.end_s for t in targets.targets) * FPS)):
        t = i / FPS
        shown = next((tg for tg in targets.targets if tg.start_s <= t < tg.end_s), None)
        upcoming = shown or next(tg for tg in targets.targets if tg.start_s > t)
        (distance, yaw), (dx, dy) = poses[upcoming.pose]
        a = np.radians(yaw)  # head → display, turned by the yaw the estimator measures
        rot = np.array([[-np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, -np.cos(a)]])
        head = SimpleNamespace(display=SimpleNamespace(position=np.array([0.0, 0.03, distance]), rotation=rot))
        raw = None if shown is None else (shown.x - dx, shown.y - dy)  # the estimate is off by -offset
        samples.add(int(t * 1e9), SimpleNamespace(screen_raw=raw, head_estimate=head))
    profile, report = fit_profile(targets, samples, 0, "ann", site)
    assert profile.viewer_distance == pytest.approx(0.65) and profile.yaw_deg == pytest.approx(0.0, abs=1e-6)
    assert [p.label for p in profile.poses] == ["left", "far"]
    left, far = profile.poses
    assert (left.distance, left.yaw_deg) == (pytest.approx(0.66), pytest.approx(24.0))
    assert (far.distance, far.yaw_deg) == (pytest.approx(1.0), pytest.approx(0.0, abs=1e-6))
    probe = np.array([0.1, 0.05])
    np.testing.assert_allclose(profile.correction.apply(probe) - probe, (0.01, -0.005), atol=1e-9)
    np.testing.assert_allclose(left.correction.apply(probe) - probe, (-0.03, 0.0), atol=1e-9)
    np.testing.assert_allclose(far.correction.apply(probe) - probe, (0.0, 0.03), atol=1e-9)
    assert [p["pose"] for p in report["poses"]] == ["left", "far"]
    assert all(max(p["error_after_deg"]) < 1e-6 for p in report["poses"])


def test_a_scripted_multi_pose_calibration_holds_each_pose_for_its_targets(layout):  # noqa: F811
    from gazelink.sender.calibration import with_poses

    targets = with_poses(standard_grid(0.60, 0.34, dwell_s=0.5, settle_s=0.1), ("left",), pause_s=0.3)
    shots = clips.calibration_clip(layout.site(SITE), targets, FPS, REST,
                                   poses={"left": ((0.0, 0.03, 0.7), 25.0)})
    first_left = targets.subset("left").targets[0]
    for i, shot in enumerate(shots):
        t = i / FPS
        in_left = t >= first_left.start_s - 0.3  # the pause before a pose is spent taking it
        assert shot.yaw_deg == (25.0 if in_left else 0.0)
        assert shot.eye_display == ((0.0, 0.03, 0.7) if in_left else tuple(REST))
