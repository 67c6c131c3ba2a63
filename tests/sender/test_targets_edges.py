"""Calibration targets (sender/calibration/targets.py) at their edges: the defaults, the scale the
fit divides by, the grid's checks on both sides of each bound, the further poses' timing and
labels, what the user is told for each pose, and which samples a target's pair takes at the
settle, end and count bounds (each one a mutant the behavioural calibration tests let through,
bench/mutation.sh)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gazelink.sender.calibration import targets as tg

S = 1_000_000_000


def test_a_target_and_a_target_list_default_to_no_time_the_rest_pose_and_a_0_6_s_settle():
    t = tg.CalibrationTarget(0.1, -0.2)
    assert (t.start_s, t.end_s, t.pose) == (0.0, 0.0, "")
    assert tg.TargetList(0.6, 0.34, (t,)).settle_s == 0.6
    assert tg.standard_grid(0.6, 0.34).settle_s == 0.6


def test_targets_and_target_lists_are_frozen():
    t = tg.CalibrationTarget(0.1, -0.2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        t.x = 0.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        tg.TargetList(0.6, 0.34, (t,)).settle_s = 0.0  # type: ignore[misc]


def test_the_scale_is_half_the_display_each_way():
    assert tg.TargetList(0.6, 0.34, ()).scale == (0.3, 0.17)


def test_the_rest_pose_comes_first_then_the_others_in_order_of_appearance():
    targets = tuple(tg.CalibrationTarget(0.0, 0.0, pose=p) for p in ("left", "", "near", "left", ""))
    assert tg.TargetList(0.6, 0.34, targets).poses() == ("", "left", "near")
    assert tg.TargetList(0.6, 0.34, targets[2:3]).poses() == ("near",)


@pytest.mark.parametrize("kwargs", [
    dict(display_width=0.0), dict(display_height=0.0), dict(margin=0.5), dict(margin=-0.01),
    dict(dwell_s=0.6, settle_s=0.6), dict(settle_s=-0.1),
])
def test_the_grid_refuses_each_bound_in_its_own_words(kwargs):
    args = dict(display_width=0.6, display_height=0.34) | kwargs
    with pytest.raises(ValueError) as err:
        tg.standard_grid(**args)
    assert str(err.value) == "need a positive display size, 0 <= margin < 0.5 and dwell_s > settle_s >= 0"


def test_the_grid_takes_no_margin_and_no_settle():
    grid = tg.standard_grid(0.6, 0.34, margin=0.0, settle_s=0.0)
    assert grid.settle_s == 0.0
    assert (grid.points()[0] == [-0.3, 0.17]).all() and (grid.points()[8] == [0.3, -0.17]).all()


def test_what_the_user_is_told_for_each_pose():
    assert tg.POSE_INSTRUCTIONS == {
        "left": "turn your head to your left (about 25°) and keep following the dots with your eyes",
        "right": "turn your head to your right (about 25°) and keep following the dots with your eyes",
        "near": "lean in, closer to the screen (about 50 cm)",
        "far": "lean back, farther from the screen (about 1 m)",
    }


def test_each_pose_waits_2_s_by_default_and_holds_its_targets_as_long_as_the_grid_did():
    """A grid whose first target starts late (at 1 s) and lasts 2 s: each pose's targets last
    2 s too, the first one 2 s after the grid's end."""
    grid = tg.TargetList(0.6, 0.34, (tg.CalibrationTarget(-0.1, 0.1, 1.0, 3.0),
                                     tg.CalibrationTarget(0.1, -0.1, 3.0, 5.0)))
    full = tg.with_poses(grid, ("left",))
    left = full.subset("left").targets
    assert left[0].start_s == 7.0
    assert [t.end_s - t.start_s for t in left] == [2.0] * 5
    assert tg.with_poses(grid, ("left",), dwell_s=0.5).subset("left").targets[0].end_s == 7.5


def test_a_pose_label_is_1_to_32_characters_without_surrounding_spaces():
    grid = tg.standard_grid(0.6, 0.34)
    assert tg.with_poses(grid, ("p" * 32,)).poses() == ("", "p" * 32)
    for bad in ("p" * 33, "", " left", "left "):
        with pytest.raises(ValueError) as err:
            tg.with_poses(grid, (bad,))
        assert str(err.value) == f"pose label {bad!r}: 1 to 32 characters, no surrounding spaces"
    with pytest.raises(ValueError) as err:
        tg.with_poses(tg.TargetList(0.6, 0.34, ()), ("left",))
    assert str(err.value) == "the grid has no targets"


ONE = tg.TargetList(0.6, 0.34, (tg.CalibrationTarget(0.05, -0.02, 0.0, 2.0),), settle_s=0.6)


def test_a_pair_takes_the_sample_just_at_the_settle_time_times_counted_from_0_by_default():
    est, tru = tg.pairs_from_samples(ONE, np.array([600_000_000]), np.array([[0.01, 0.02]]), min_samples=1)
    assert est.tolist() == [[0.01, 0.02]] and tru.tolist() == [[0.05, -0.02]]
    # a nanosecond before it: none
    est, _ = tg.pairs_from_samples(ONE, np.array([599_999_999]), np.array([[0.01, 0.02]]), min_samples=1)
    assert est.shape == (0, 2)


def test_a_sample_at_the_targets_end_is_no_longer_its():
    est, _ = tg.pairs_from_samples(ONE, np.array([1 * S, 2 * S]), np.array([[0.01, 0.02], [0.3, 0.3]]), min_samples=1)
    assert est.tolist() == [[0.01, 0.02]]


def test_a_target_needs_5_samples_by_default():
    t = np.arange(5) * 100_000_000 + 1 * S
    pts = np.tile([0.01, 0.02], (5, 1))
    assert len(tg.pairs_from_samples(ONE, t, pts)[0]) == 1
    assert len(tg.pairs_from_samples(ONE, t[:4], pts[:4])[0]) == 0


def test_timestamps_and_points_must_pair_up():
    with pytest.raises(ValueError) as err:
        tg.pairs_from_samples(ONE, np.array([1 * S, 2 * S]), np.array([[0.0, 0.0]]))
    assert str(err.value) == "2 timestamps but 1 points"
