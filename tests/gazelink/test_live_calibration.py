"""The c key of a `join` window (gazelink.live_calibration), with real parts: our avatar rendered
as site a's webcam sees it following the nine targets (the closed loop), read as a video by the
send loop's own EstimatorSource with the real landmark models, behind the CalibratingSource that
join puts there; the targets drawn by the real renderer (headless EGL)."""

from __future__ import annotations

import numpy as np

from gazelink.live_calibration import CalibratingSource, LiveCalibration, target_pixel
from gazelink.sender.calibration import load_profile
from gazelink.sender.capture import VideoCapture
from gazelink.sender.estimator import GazeEstimator
from gazelink.sender.sources import EstimatorSource
from tests.sender.closed_loop import CAMERA, REST, SITE, landmarker, layout, quiet, sim  # noqa: F401
from tests.support import clips

FPS = 30.0
T0 = 50_000_000_000  # the session's clock when c is pressed
W, H = 320, 180


def test_c_shows_each_target_where_it_is_collects_the_estimator_and_hands_it_the_fit(sim, layout, landmarker,
                                                                                       tmp_path):
    from gazelink.receiver.render import Renderer

    now = [T0]
    estimator = GazeEstimator(landmarker, CAMERA, layout, SITE)
    calibration = LiveCalibration(layout, SITE, estimator, lambda: now[0], tmp_path / "out" / "me.toml",
                                  dwell_s=0.5, settle_s=0.2)
    shots = clips.calibration_clip(layout.site(SITE), calibration.targets, FPS, REST, lighting=quiet())
    video = clips.write_clip(tmp_path / "calibration.mkv", sim, shots, FPS)
    source = CalibratingSource(EstimatorSource(VideoCapture(video, realtime=False, start_ns=T0), estimator,
                                               lambda: now[0]), calibration)
    renderer = Renderer(W, H, {})
    assert calibration.start() and calibration.running
    assert calibration.note is None
    seen = set()
    try:
        while source.next_time() is not None:
            items = source.take(now[0])  # the send thread's take: the frame estimated and collected
            if not items:
                continue
            now[0] = items[0].capture_ns
            shown = calibration.current(now[0])
            if shown is None or shown[0] in seen:
                continue
            seen.add(shown[0])
            renderer.render([], np.eye(4), np.eye(4), np.zeros(3))  # an empty frame, then the target
            calibration.draw(renderer, now[0])
            red = np.argwhere((renderer.read()[..., 0].astype(int) - renderer.read()[..., 2]) > 120)
            x, y = target_pixel(shown[1], calibration.targets.display_width, calibration.targets.display_height,
                                W, H)
            assert len(red) > 50 and np.abs(red.mean(axis=0) - (y, x)).max() < 1.5, (shown[0], red.mean(axis=0))
            assert calibration.note == f"calibrating: look at the red dot ({shown[0] + 1} of 9)"
        assert seen == set(range(9))
        assert estimator.profile is None  # nothing applied while calibrating
        calibration.draw(renderer, T0 + int(4.5e9))  # past the last target: the fit
    finally:
        renderer.release()
        source.close()
    assert not calibration.running and calibration.profile is not None and calibration.error_deg is not None
    before, after = calibration.error_deg
    assert after < before / 2, calibration.error_deg  # the fit's targets: corrected far better than raw
    assert calibration.note == f"calibrated: {before:.1f} -> {after:.1f} deg"
    saved = load_profile(tmp_path / "out" / "me.toml")
    assert saved.correction.model == calibration.profile.correction.model
    source.take(now[0])  # the send thread's next take hands the profile over
    assert estimator.profile is calibration.profile and estimator.tail.profile is calibration.profile


def test_without_an_estimator_c_says_there_is_nothing_to_calibrate(layout, tmp_path, caplog):
    calibration = LiveCalibration(layout, SITE, None, lambda: 0, tmp_path / "me.toml")
    assert not calibration.start() and not calibration.running
    assert "nothing to calibrate" in caplog.text
    assert calibration.note == "calibrate: nothing to calibrate with this source"
    assert not (tmp_path / "me.toml").exists()
