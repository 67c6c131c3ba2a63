"""The estimator pipeline on our rendered avatar (the closed loop), and `gazelink send --video` over a
real socket: LOST without a face (and still publishing), tracking with one, blinks, snapping, the
far face found by the tiled re-detection, and a corrupt model file as one clear line."""

from __future__ import annotations

import json
import shutil
from itertools import pairwise
import subprocess
import sys

import numpy as np
import pytest

from tests.support import clips, system
from gazelink.protocol import codec
from gazelink.protocol.messages import BlinkEvent, GazeState, HeadPose, TrackingState
from gazelink.protocol.transport import Tap
from gazelink.sender.estimator import STAGES, EstimatorConfig, GazeEstimator
from gazelink.sender.gaze_tail import RoomResolver
from gazelink.sender.gaze import LID_MODEL, ray_through
from gazelink.sender.room_hit import on_screen_point, to_display
from tests.published import capture
from tests.support import live
from tests.support.ports import ANY
from tests.sender.closed_loop import (  # noqa: F401
    CAMERA,
    REMOTE,
    REST,
    SITE,
    landmarker,
    layout,
    layout_file,
    quiet,
    render_shots,
    sim,
)

MS = 1_000_000
PERIOD = 33 * MS


def estimator(landmarker, layout, **config) -> GazeEstimator:
    return GazeEstimator(landmarker, CAMERA, layout, SITE, config=EstimatorConfig(**config))


def test_no_face_means_lost_and_a_state_every_frame(landmarker, layout):
    est = estimator(landmarker, layout)
    grey = np.full((480, 640, 3), 90, np.uint8)
    results = [est.process(grey, i * PERIOD) for i in range(3)]
    for r in results:
        assert r.gaze.tracking == TrackingState.LOST and r.gaze.confidence == 0.0
        assert r.head is None and r.blinks == () and r.messages == [r.gaze]
        assert list(r.timings) == list(STAGES)
        assert all(r.timings[a] <= r.timings[b] for a, b in pairwise(STAGES))


def test_a_rendered_face_is_tracked_and_its_gaze_follows_the_eyes(sim, landmarker, layout):
    site = layout.site(SITE)
    points = [(-0.22, 0.0), (0.22, 0.0), (0.0, 0.12), (0.0, -0.12)]
    shots = clips.fixations(site, REST, points, 3, lighting=quiet(), noise_seed=1)
    frames = render_shots(sim, shots)
    est = estimator(landmarker, layout)
    results = [est.process(f, i * PERIOD) for i, f in enumerate(frames)]
    assert all(r.gaze.tracking != TrackingState.LOST for r in results)
    assert all(isinstance(r.head, HeadPose) for r in results)
    assert all(r.head_estimate is not None and abs(r.head_estimate.display.position[2] - REST[2]) < 0.06
               for r in results)
    raw = np.array([r.screen_raw for r in results]).reshape(4, 3, 2).mean(axis=1)
    # uncalibrated, so not exact; but the gaze moves the way the eyes do, by much of the way
    assert raw[1, 0] - raw[0, 0] > 0.15 and raw[2, 1] - raw[3, 1] > 0.06
    assert results[-1].gaze.tracking in (TrackingState.FIXATION, TrackingState.TRACKING)
    # the lid-aperture model (opt-in, sender.gaze.LID_MODEL) on the same frames: looking down lands
    # below looking straight across, and lower than with the default model (the lid's parallax seen
    # from the camera above undone)
    lid = estimator(landmarker, layout, eye=LID_MODEL)
    raw_lid = np.array([lid.process(f, i * PERIOD).screen_raw for i, f in enumerate(frames)]).reshape(4, 3, 2)
    raw_lid = raw_lid.mean(axis=1)
    assert raw_lid[1, 0] - raw_lid[0, 0] > 0.15
    assert raw_lid[3, 1] < min(raw_lid[0, 1], raw_lid[1, 1]) - 0.03
    assert raw_lid[3, 1] < raw[3, 1] - 0.03
    assert results[-1].gaze.confidence > 0
    # each fixation is a point in the room behind the screen: on something, or the remote eyes
    for r in results:
        assert to_display(site, np.asarray(r.gaze.fixation))[2] < 0
        if r.gaze.target:
            assert r.gaze.target == REMOTE and r.hit is None
            assert np.allclose(r.gaze.fixation, layout.site(REMOTE).seat.eyes)
        else:
            assert r.hit is not None and r.hit.name in ("wall", "floor", "table", "head", "torso", "rail")
            assert np.allclose(r.gaze.fixation, r.hit.point)


def test_idle_between_frames_takes_the_mesh_refresh_off_the_frames_and_keeps_the_gaze(sim, landmarker, layout):
    site = layout.site(SITE)
    shots = clips.fixations(site, REST, [(-0.2, 0.0), (0.2, 0.05)], 12, lighting=quiet(), noise_seed=2)
    frames = render_shots(sim, shots)
    plain, ahead = estimator(landmarker, layout), estimator(landmarker, layout)
    inline = {"plain": 0, "ahead": 0}
    for i, f in enumerate(frames):
        a = plain.process(f, i * PERIOD)
        b = ahead.process(f, i * PERIOD)
        ahead.idle()
        ahead.idle()  # a second call has nothing left to do
        if i >= 6:  # once settled: a mesh run on the way to a sample
            inline["plain"] += not a.landmarks.face.mesh_reused
            inline["ahead"] += not b.landmarks.face.mesh_reused
        assert b.gaze.tracking != TrackingState.LOST
        assert np.linalg.norm(np.subtract(a.screen_raw, b.screen_raw)) < 0.03  # metres on the screen
    assert inline["plain"] >= 1 and inline["ahead"] == 0


def test_a_blink_is_one_event_and_counts(sim, landmarker, layout):
    site = layout.site(SITE)
    lids = [1.0] * 20 + [0.6, 0.2, 0.0, 0.0, 0.0, 0.0, 0.3, 0.6, 0.85] + [1.0] * 8  # ~0.3 s
    shots = [clips.look_at_screen(site, REST, (0.05, 0.02), openness=(o, o), lighting=quiet(i))
             for i, o in enumerate(lids)]
    est = estimator(landmarker, layout)
    results = [est.process(f, i * PERIOD) for i, f in enumerate(render_shots(sim, shots))]
    events = [(i, b) for i, r in enumerate(results) for b in r.blinks]
    assert len(events) == 1
    i, blink = events[0]
    assert isinstance(blink, BlinkEvent) and blink.blink_count == 1
    # while the lids are down, or at the latest as they reopen (the detector may know a blink
    # only when the lids come back up)
    assert 21 <= i <= 28
    assert results[-1].gaze.blink_count == 1
    # each shut eye measures under the 0.35 close threshold (models/avatar.py: the lower lid is
    # shaded as skin, so the iris model no longer reads a slit under a shut lid)
    for side in ("openness_left", "openness_right"):
        assert min(getattr(r.gaze, side) for r in results[20:28]) < 0.35 < 0.8 < getattr(results[10].gaze, side)


def test_snapping_to_the_remote_eyes_and_the_room_behind_the_screen(layout):
    room = RoomResolver(layout, SITE)
    site = layout.site(SITE)
    eye = np.asarray(REST)
    b_eyes = np.asarray(layout.site(REMOTE).seat.eyes)
    drawn = on_screen_point(eye, to_display(site, b_eyes))
    assert drawn is not None and room.screen_targets(eye) == {REMOTE: drawn}
    at = ray_through(eye, np.array([drawn[0] + 0.01, drawn[1], 0.0])).direction  # 1 cm off
    screen, ray, hit, snap = room.resolve(eye, at, error_deg=3.0)
    assert snap.target == REMOTE and hit is None
    assert np.allclose(room.heads[REMOTE][0], b_eyes)
    away = ray_through(eye, np.array([drawn[0] + 0.15, drawn[1] - 0.05, 0.0])).direction
    for _ in range(5):  # past the release hysteresis
        screen, ray, hit, snap = room.resolve(eye, away, error_deg=3.0)
    assert snap.target == "" and hit is not None and hit.name != "head"
    assert screen == pytest.approx((drawn[0] + 0.15, drawn[1] - 0.05))


def test_a_far_face_is_found_by_the_tiled_detection(sim, landmarker, layout):
    site = layout.site(SITE)
    frame = render_shots(sim, [clips.look_at_screen(site, (0.0, 0.03, 1.5), (0.0, 0.0), lighting=quiet())])[0]
    assert estimator(landmarker, layout, tiled_redetect=False).process(frame, 0).gaze.tracking == TrackingState.LOST
    found = estimator(landmarker, layout, redetect_tiles_per_frame=9).process(frame, 0)  # all tiles at once
    assert found.gaze.tracking != TrackingState.LOST
    assert abs(found.head_estimate.display.position[2] - 1.5) < 0.15
    # one tile per frame (the default): found within nine frames, then tracked
    est = estimator(landmarker, layout)
    states = [est.process(frame, i * PERIOD).gaze.tracking for i in range(9)]
    first = next(i for i, s in enumerate(states) if s != TrackingState.LOST)
    assert all(s != TrackingState.LOST for s in states[first:])


@pytest.fixture(scope="module")
def clip_with_a_gap(sim, layout, tmp_path_factory):
    """A video: 20 frames without anyone (a grey frame), then 20 of the avatar."""
    import cv2

    site = layout.site(SITE)
    path = tmp_path_factory.mktemp("clip") / "gap.mkv"
    frames = [np.full((480, 640, 3), 90, np.uint8)] * 20
    frames += render_shots(sim, clips.fixations(site, REST, [(0.1, 0.0), (-0.1, 0.05)], 10, lighting=quiet(),
                                                noise_seed=5))
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (640, 480))
    for f in frames:
        out.write(f)
    out.release()
    return path


def test_send_video_publishes_lost_then_tracking_with_capture_times(clip_with_a_gap, layout_file, tmp_path):
    stats_file = tmp_path / "stats.json"
    proc, bound = live.listening("send", "--site", SITE, "--layout", str(layout_file), "--bind", ANY,
                                 "--clock-bind", ANY, "--video", str(clip_with_a_gap), "--stats", str(stats_file),
                                 ready_file=tmp_path / "ready.json", stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                 text=True)
    got, err, rc = capture(bound["publish"], proc, tap=Tap([bound["publish"]]))
    assert rc == 0, err
    stats = json.loads(stats_file.read_text())
    # the iris model is woken before frames 2..40 and before the end is found, for each frame
    # the loop has time to wait for: on a loaded machine it may have none (the schedule itself
    # is tested with an injected clock in test_sources.py)
    assert stats["frames"] == 40 and 0 <= stats["warm_ups"] <= 40
    frames = [codec.decode_frame(r.data) for r in got]
    gaze = [(f.packet.capture_ns, f.packet.body) for f in frames if isinstance(f.packet.body, GazeState)]
    heads = [f.packet.body for f in frames if isinstance(f.packet.body, HeadPose)]
    # a slow joiner may miss the first few; the rest are all there, in order, one per frame
    states = [g.tracking for _, g in gaze]
    lost = states.count(TrackingState.LOST)
    assert 1 <= lost <= 20 and all(s == TrackingState.LOST for s in states[:lost])
    assert len(states) - lost == 20 and all(s != TrackingState.LOST for s in states[lost:])
    assert len(heads) == 20
    stamps = np.diff([t for t, _ in gaze])
    assert np.all(np.abs(stamps - 1e9 / 30) < 2e6)  # the video's own frame times


def test_a_corrupt_or_missing_model_file_is_one_line(clip_with_a_gap, tmp_path):
    from gazelink.models import registry

    for name in registry.MODELS:
        shutil.copy(registry.MODEL_DIR / name, tmp_path / name)
    damaged = tmp_path / registry.FACE_LANDMARKS
    data = bytearray(damaged.read_bytes())
    data[len(data) // 2] ^= 0xFF
    damaged.write_bytes(bytes(data))
    for expect in ("sha256 mismatch", "missing"):
        run = live.run("send", "--video", str(clip_with_a_gap), "--fast", "--model-dir", str(tmp_path),
                       "--bind", ANY)
        assert run.returncode == 2 and "Traceback" not in run.stderr, run.stderr
        errors = [line for line in run.stderr.splitlines() if line.startswith("gazelink: error:")]
        assert len(errors) == 1 and expect in errors[0] and registry.FACE_LANDMARKS in errors[0], run.stderr
        if damaged.exists():
            damaged.unlink()


def test_bf16_on_a_cpu_without_it_says_the_models_run_in_f32(clip_with_a_gap):
    from gazelink.sender.inference import available_backends, native_bf16

    if "openvino" not in available_backends():
        system.require("openvino")
    run = live.run("send", "--video", str(clip_with_a_gap), "--fast", "--precision", "bf16", "--bind", ANY)
    assert run.returncode == 0, run.stderr
    warned = [line for line in run.stderr.splitlines() if "no native bf16" in line]
    assert len(warned) == (0 if native_bf16() else 1), run.stderr


def test_a_bad_warm_up_is_one_line_before_any_device_opens(clip_with_a_gap):
    for bad in ("-1", "31", "soon"):
        run = live.run("send", "--video", str(clip_with_a_gap), "--warm-up-ms", bad, "--bind", ANY)
        assert run.returncode == 2 and "Traceback" not in run.stderr, run.stderr
        errors = [line for line in run.stderr.splitlines() if line.startswith("gazelink: error:")]
        assert len(errors) == 1 and "--warm-up-ms" in errors[0], run.stderr


def test_hid_samples_go_through_the_same_room_resolution(layout):
    from gazelink.protocol.messages import Eyes
    from gazelink.sender.capture import HidSample
    from gazelink.sender.estimator import HidEstimator

    site = layout.site(SITE)
    est = HidEstimator(layout, SITE)
    eyes_l, eyes_r = (0.03, 0.03, 0.65), (-0.03, 0.03, 0.65)
    drawn = on_screen_point(np.array([0.0, 0.03, 0.65]), to_display(site, np.asarray(layout.site(REMOTE).seat.eyes)))
    at = [est.process(HidSample(i * 8 * MS, drawn, eyes_l, eyes_r, None), i * 8 * MS) for i in range(5)]
    assert all(r.gaze.target == REMOTE for r in at)
    assert np.allclose(at[-1].gaze.fixation, layout.site(REMOTE).seat.eyes)
    away = [est.process(HidSample((10 + i) * 8 * MS, (0.2, -0.1), eyes_l, eyes_r, None), (10 + i) * 8 * MS)
            for i in range(8)]
    assert away[-1].gaze.target == "" and away[-1].hit is not None
    blink = est.process(HidSample(200 * MS, (0.2, -0.1), eyes_l, eyes_r, None, ((Eyes.BOTH, 100 * MS, 120 * MS),)),
                        200 * MS)
    assert [b.blink_count for b in blink.blinks] == [1] and blink.gaze.blink_count == 1
    lost = est.process(None, 300 * MS)
    assert lost.gaze.tracking == TrackingState.LOST and lost.gaze.confidence == 0.0


def test_the_calibration_is_weighted_by_the_head_turn_from_facing_the_screen():
    from gazelink.sender.calibration import Correction, Model, Profile
    from gazelink.sender.estimator import corrected_point
    from gazelink.sender.head_pose import head_yaw_deg

    def facing(yaw_deg: float) -> np.ndarray:  # head → display: +z of the head towards −z, turned
        a = np.radians(180.0 + yaw_deg)
        return np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])

    # signed: facing(a) turns the head's forward towards the display's −x for a > 0
    assert head_yaw_deg(facing(0.0)) == pytest.approx(0.0, abs=1e-6)
    assert head_yaw_deg(facing(30.0)) == pytest.approx(-30.0)
    assert head_yaw_deg(facing(-30.0)) == pytest.approx(30.0)
    profile = Profile("ann", Correction(Model.OFFSET, ((0.01, -0.02),), (0.3, 0.17)), 0.6, 0.34, 0.65)
    eye = np.array([0.0, 0.03, 0.65])
    raw = (0.1, 0.05)
    assert corrected_point(None, eye, raw, facing(0.0)) == pytest.approx(raw)
    assert corrected_point(profile, eye, raw) == pytest.approx((0.11, 0.03))  # no head pose: in full
    w = profile.pose_weight(0.65, 2.0)
    assert 0.98 < w < 1.0
    assert corrected_point(profile, eye, raw, facing(2.0)) == pytest.approx((0.1 + 0.01 * w, 0.05 - 0.02 * w))
    turned = corrected_point(profile, eye, raw, facing(35.0))
    assert 0.1 < turned[0] < 0.105 and 0.04 < turned[1] < 0.05  # mostly faded


def test_pupil_refinement_takes_the_pupil_from_the_pixels(sim, landmarker, layout):
    site = layout.site(SITE)
    points = [(-0.22, 0.0), (0.22, 0.0), (0.0, 0.12), (0.0, -0.12)]
    frames = render_shots(sim, clips.fixations(site, REST, points, 2, lighting=quiet(), noise_seed=2))
    plain = [estimator(landmarker, layout).process(f, i * PERIOD) for i, f in enumerate(frames)]
    refined_est = estimator(landmarker, layout, pupil_refinement=True)
    refined = [refined_est.process(f, i * PERIOD) for i, f in enumerate(frames)]
    raw = np.array([r.screen_raw for r in refined]).reshape(4, 2, 2).mean(axis=1)
    assert raw[1, 0] - raw[0, 0] > 0.15 and raw[2, 1] - raw[3, 1] > 0.06
    # another eye point, so another ray: the pupil's own pixels, not the iris model's centre
    moved = [np.hypot(*np.subtract(a.screen_raw, b.screen_raw)) for a, b in zip(plain, refined, strict=True)]
    assert max(moved) > 0.002
    assert all(r.gaze.tracking != TrackingState.LOST for r in refined)
    with pytest.raises(ValueError):
        EstimatorConfig(pupil_depth=0.05)


def test_a_mesh_runs_motion_reference_is_made_between_frames_or_at_the_next(landmarker, layout):
    """The motion reference a mesh run leaves (~0.5 ms) is made in `idle`, off the frame's path,
    or, with no idle between, when the next frame starts; without idle the landmarks are the
    landmark stage's own `estimate`'s (which makes it at once), frame by frame."""
    from gazelink.sender.landmarks import eyes_of
    from tests.sender.test_pipeline import moving_photo

    frames = moving_photo(30)
    with_idle, without = estimator(landmarker, layout), estimator(landmarker, layout)
    direct, deferred, made_in_idle = None, 0, 0
    for k, frame in enumerate(frames):
        with_idle.process(frame, k * 33_333_333)
        due = with_idle._previous_half is not None and with_idle._previous_half.reference_due
        with_idle.idle()
        made_in_idle += due and with_idle._previous.face.reference is not None
        b = without.process(frame, k * 33_333_333)
        deferred += without._previous_half is not None and without._previous_half.reference_due
        direct = landmarker.estimate(frame, direct)
        assert (direct.face is None) == (b.landmarks.face is None)
        if direct.face is not None:
            assert np.array_equal(direct.face.landmarks, b.landmarks.face.landmarks)
            assert [e.iris.tolist() for e in eyes_of(direct)] == [e.iris.tolist() for e in eyes_of(b.landmarks)]
            assert b.landmarks.face.mesh_reused == direct.face.mesh_reused
    assert deferred > 0 and made_in_idle > 0
