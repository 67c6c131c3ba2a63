"""The model observer on real rendered frames with the real ONNX landmark models, and its command."""

import json
import math

import pytest

from gazelink.commands.study import main
from gazelink.study.design import Trial, condition_named
from gazelink.study.eyes import HEAD_KNOTS_DEG, WORST_ERROR_DEG
from gazelink.study.observer import ModelObserver, ObserverConfig
from gazelink.study.ratings import read_ratings
from gazelink.study.scene import StudyDisplay


@pytest.fixture(scope="module")
def observer():
    obs = ModelObserver(StudyDisplay(0.60, 0.34, 1920, 1080), ObserverConfig(looks=2), seed=5)
    obs.calibrate()
    yield obs
    obs.close()


def test_calibration_learns_the_avatars_eyes(observer):
    fm = observer.face_model
    assert fm.frames >= 120  # 9 head turns × 15 fixations, a face found in (nearly) all
    assert all(k >= 80 for k in fm.kept)
    assert all(r < 1.0 for r in fm.residual_deg), fm.residual_deg
    # the far eye of a turned head is trusted less than the near one: at 35° the far (left) eye,
    # which the nose hides at 40°, reads 7-14 cm off at 70 cm, and must weigh next to nothing
    right, left = fm.eyes
    assert right.sigma_at(math.radians(35)) < left.sigma_at(math.radians(35))
    assert left.sigma_at(math.radians(35)) > 4 * right.sigma_at(math.radians(35)), (left, right)
    # every turn of the calibration has its figure, for each eye: one the eye was not seen at is
    # the worst, not filled in from the turn beside it
    assert all(len(e.sigma_deg) == len(HEAD_KNOTS_DEG) for e in fm.eyes)
    assert all(s <= WORST_ERROR_DEG for e in fm.eyes for s in e.sigma_deg)


@pytest.mark.parametrize("cond,offset", [("70cm", 0.0), ("70cm", 12.0), ("150cm", -4.0), ("70cm-35deg", 2.0)])
def test_judged_from_the_frames_where_the_gaze_meets_the_face_plane(observer, cond, offset):
    j = observer.judge(Trial(0, condition_named(cond), offset, 1), blinks_s=())
    assert j.looks == 2
    assert j.truth[0] == pytest.approx(offset / 100, abs=1e-3)
    assert abs(j.estimate[0] - j.truth[0]) < 0.02 and abs(j.estimate[1]) < 0.025, j
    if offset == 0.0:
        assert j.rating >= 4
    if abs(offset) >= 10:
        assert j.rating == 1


def test_a_look_during_a_blink_is_replaced_by_a_later_one(observer):
    cond = condition_named("70cm")
    trial = Trial(4, cond, 0.0, 1)
    t0 = 4 * 3.0  # the session clock: 3 s per trial
    plain = observer.judge(trial, blinks_s=())
    blinked = observer.judge(trial, blinks_s=(t0 + 0.28,))  # lids shut around the first look (0.35 s)
    assert plain.looks == blinked.looks == 2
    assert plain.response_time_s == pytest.approx(0.65)
    assert blinked.response_time_s == pytest.approx(0.95)


def test_observe_command_perfect_observer_writes_the_csvs_and_plots(tmp_path, capsys):
    out = tmp_path / "obs"
    assert main(["observe", "--estimator", "truth", "--participants", "2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for name in ("70cm", "150cm", "70cm-35deg"):
        assert f"{name}: eye-contact width 8.0 cm" in text and "bias +0.0 cm" in text
    for who in ("model1", "model2"):
        rows = read_ratings(out / f"{who}.csv")
        assert len(rows) == 126 and {r.participant for r in rows} == {who}
    for f in ("rating_vs_offset_cm.png", "rating_vs_angle_deg.png", "width_summary.png", "summary.json",
              "means.csv", "observer_trials.csv", "observer.json"):
        assert (out / f).stat().st_size > 0, f
    summary = json.loads((out / "summary.json").read_text())
    assert [c["width_cm"] for c in summary["conditions"]] == [8.0, 8.0, 8.0]
    # a second run does not overwrite the first one's CSVs unless told to
    assert main(["observe", "--estimator", "truth", "--participants", "2", "--out", str(out)]) == 2
    assert "exists; pass --force" in capsys.readouterr().err


def test_the_senders_own_estimator_can_stand_in_for_the_observers_eyes():
    """Wiring only: the sender's gaze stage, fed the observer's view, finds a gaze point on the face
    plane (its accuracy on this avatar is a reported figure, not a test: docs/study.md)."""
    obs = ModelObserver(StudyDisplay(0.60, 0.34, 1280, 720), ObserverConfig(looks=2, estimator="sender"), seed=2)
    try:
        assert obs.calibrate() is None
        j = obs.judge(Trial(0, condition_named("70cm"), 0.0, 1), blinks_s=())
    finally:
        obs.close()
    assert j.looks == 2 and j.estimate is not None
    assert abs(j.estimate[0]) < 0.25 and abs(j.estimate[1]) < 0.25
