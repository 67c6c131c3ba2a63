"""Target snapping at its edges: the tuned defaults, each validation on both sides of its bound
with its own words, gaze exactly on the snap and release radii, the hold and the acquire counts
when interrupted, non-finite input and the result's point and distance (each one a mutant the
behavioural snapping tests let through, bench/mutation.sh)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from gazelink.sender import snapping as sn

#: An error radius that is exact in binary, as are its snap (×1) and release (×1.5) radii.
R = 0.0625
B = (0.0, 0.0)
C = (0.5, 0.0)


def targets_of(snapper: sn.TargetSnapper, gazes, targets=None, radius: float = R) -> list[str]:
    targets = {"b": B} if targets is None else targets
    return [snapper.update(g, targets, radius).target for g in gazes]


def test_the_tuned_defaults():
    assert dataclasses.asdict(sn.SnapParams()) == {
        "snap_factor": 1.0, "release_factor": 1.5, "acquire_frames": 1, "release_frames": 3, "hold_frames": 15,
        "min_radius_m": 0.01, "max_radius_m": 0.15,
    }
    assert sn.TargetSnapper().params == sn.SnapParams()


def test_settings_and_results_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        sn.SnapParams().hold_frames = 1  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        sn.SnapResult("", None, math.nan).target = "b"  # type: ignore[misc]


REFUSALS = [
    ({"snap_factor": 0.0}, "need 0 < snap_factor <= release_factor"),
    ({"snap_factor": 1.6}, "need 0 < snap_factor <= release_factor"),
    ({"acquire_frames": 0}, "acquire_frames and release_frames >= 1, hold_frames >= 0"),
    ({"release_frames": 0}, "acquire_frames and release_frames >= 1, hold_frames >= 0"),
    ({"hold_frames": -1}, "acquire_frames and release_frames >= 1, hold_frames >= 0"),
    ({"min_radius_m": 0.0}, "need 0 < min_radius_m <= max_radius_m"),
    ({"min_radius_m": 0.2}, "need 0 < min_radius_m <= max_radius_m"),
]


@pytest.mark.parametrize("kw,message", REFUSALS)
def test_bad_settings_are_refused_in_their_own_words(kw, message):
    with pytest.raises(ValueError) as err:
        sn.SnapParams(**kw)
    assert str(err.value) == message


@pytest.mark.parametrize("kw", [{"snap_factor": 1.5}, {"snap_factor": 1e-6}, {"acquire_frames": 1, "release_frames": 1},
                                {"hold_frames": 0}, {"min_radius_m": 0.15}])
def test_settings_on_their_bounds_are_accepted(kw):
    p = sn.SnapParams(**kw)
    assert all(getattr(p, k) == v for k, v in kw.items())


def test_a_new_snapper_has_no_target():
    snapper = sn.TargetSnapper()
    assert snapper.target == ""
    # a blink before any gaze: nothing to hold, nothing snapped
    first = snapper.update(None, {"b": B}, R)
    assert first.target == "" and first.point is None and math.isnan(first.distance_m)


def test_degrees_to_metres_is_the_tangent_at_the_viewers_distance():
    assert sn.degrees_to_metres(45.0, 0.6) == pytest.approx(0.6)
    assert sn.degrees_to_metres(0.0, 0.6) == 0.0
    assert sn.degrees_to_metres(3.0, 2.0) == pytest.approx(2.0 * math.tan(math.radians(3.0)))


def test_a_gaze_exactly_on_the_snap_radius_snaps():
    assert targets_of(sn.TargetSnapper(), [(R, 0.0)]) == ["b"]
    assert targets_of(sn.TargetSnapper(), [(R * 1.0001, 0.0)]) == [""]


def test_a_gaze_exactly_on_the_release_radius_keeps_the_target():
    snapper = sn.TargetSnapper(sn.SnapParams(release_frames=1))
    assert targets_of(snapper, [B, (1.5 * R, 0.0), (1.5 * R, 0.0), (1.5001 * R, 0.0)]) == ["b", "b", "b", ""]


def test_the_radius_is_clamped_to_its_range_and_an_infinite_one_is_the_largest():
    # gaze 1 cm from the target: at the 1 cm floor exactly
    assert targets_of(sn.TargetSnapper(), [(0.01, 0.0)], radius=0.001) == ["b"]
    assert targets_of(sn.TargetSnapper(), [(0.0101, 0.0)], radius=0.001) == [""]
    assert targets_of(sn.TargetSnapper(), [(0.15, 0.0)], radius=1.0) == ["b"]
    assert targets_of(sn.TargetSnapper(), [(0.1501, 0.0)], radius=1.0) == [""]
    for bad in (math.inf, -math.inf, math.nan):
        assert targets_of(sn.TargetSnapper(), [(0.15, 0.0)], radius=bad) == ["b"], bad
        assert targets_of(sn.TargetSnapper(), [(0.1501, 0.0)], radius=bad) == [""], bad
    # the range itself is a setting
    wide = sn.TargetSnapper(sn.SnapParams(min_radius_m=0.02, max_radius_m=0.3))
    assert targets_of(wide, [(0.02, 0.0)], radius=0.0) == ["b"]
    assert targets_of(sn.TargetSnapper(sn.SnapParams(max_radius_m=0.3)), [(0.3, 0.0)], radius=1.0) == ["b"]


def test_the_snap_and_release_factors_scale_the_radius():
    p = sn.SnapParams(snap_factor=2.0, release_factor=3.0, release_frames=1)
    assert targets_of(sn.TargetSnapper(p), [(2 * R, 0.0)]) == ["b"]
    assert targets_of(sn.TargetSnapper(p), [(2.01 * R, 0.0)]) == [""]
    assert targets_of(sn.TargetSnapper(p), [B, (3 * R, 0.0), (3.01 * R, 0.0)]) == ["b", "b", ""]


def test_three_dimensional_points_use_x_and_y():
    snapper = sn.TargetSnapper()
    result = snapper.update((0.03, 0.04, 9.0), {"b": (0.0, 0.0, -5.0)}, R)
    assert result == sn.SnapResult("b", (0.0, 0.0), pytest.approx(0.05))


def test_only_x_and_y_of_a_point_need_to_be_finite():
    assert targets_of(sn.TargetSnapper(), [(0.0, 0.0, math.nan)], targets={"b": (0.0, 0.0, math.nan)}) == ["b"]


def test_a_target_with_a_non_finite_point_is_ignored_and_a_snapped_one_dropped():
    snapper = sn.TargetSnapper()
    assert targets_of(snapper, [B], targets={"b": (math.nan, 0.0)}) == [""]
    assert targets_of(snapper, [B]) == ["b"]
    assert targets_of(snapper, [B], targets={"b": (0.0, math.inf)}) == [""]
    # the other, finite one is still there to snap to
    assert targets_of(sn.TargetSnapper(), [C], targets={"b": (math.nan, 0.0), "c": C}) == ["c"]


def test_a_non_finite_gaze_is_a_missing_one():
    snapper = sn.TargetSnapper(sn.SnapParams(hold_frames=2))
    assert targets_of(snapper, [B, (math.nan, 0.0), (0.0, math.inf), (math.nan, math.nan)]) == ["b", "b", "b", ""]
    held = sn.TargetSnapper()
    held.update(B, {"b": B}, R)
    result = held.update((math.nan, 0.0), {"b": B}, R)
    assert result.target == "b" and result.point == B and math.isnan(result.distance_m)


def test_the_hold_counts_missing_frames_in_a_row():
    snapper = sn.TargetSnapper(sn.SnapParams(hold_frames=3))
    gap = [None] * 3
    # a gaze between two blinks of 3 frames each starts the count afresh
    assert targets_of(snapper, [B, *gap, (0.01, 0.0), *gap, None]) == ["b"] * 8 + [""]
    assert snapper.target == ""
    # hold_frames 0: the first missing frame drops the target
    assert targets_of(sn.TargetSnapper(sn.SnapParams(hold_frames=0)), [B, None]) == ["b", ""]


def test_a_blink_before_the_first_target_keeps_nothing():
    snapper = sn.TargetSnapper(sn.SnapParams(hold_frames=2))
    assert targets_of(snapper, [None, None, None, B]) == ["", "", "", "b"]


def test_the_acquire_count_restarts_after_a_blink_or_another_target():
    p = sn.SnapParams(acquire_frames=3)
    targets = {"b": B, "c": C}
    assert targets_of(sn.TargetSnapper(p), [B, B, None, B, B, B], targets) == ["", "", "", "", "", "b"]
    assert targets_of(sn.TargetSnapper(p), [B, B, C, B, B, B], targets) == ["", "", "", "", "", "b"]
    assert targets_of(sn.TargetSnapper(p), [B, B, (0.3, 0.0), B, B, B], targets) == ["", "", "", "", "", "b"]
    assert targets_of(sn.TargetSnapper(p), [C, C, C], targets) == ["", "", "c"]


def test_after_a_release_acquiring_again_takes_the_whole_count():
    p = sn.SnapParams(acquire_frames=2, release_frames=1)
    away = (0.3, 0.0)
    assert targets_of(sn.TargetSnapper(p), [B, B, away, B, B, B]) == ["", "b", "", "", "b", "b"]


def test_the_release_count_restarts_when_the_gaze_comes_back():
    snapper = sn.TargetSnapper(sn.SnapParams(release_frames=3))
    out, back = (2 * R, 0.0), (R, 0.0)
    assert targets_of(snapper, [B, out, out, back, out, out, out]) == ["b", "b", "b", "b", "b", "b", ""]


def test_a_switch_to_another_target_starts_its_release_count_afresh():
    snapper = sn.TargetSnapper(sn.SnapParams(release_frames=2))
    targets = {"b": B, "c": C}
    out_of_c = (C[0] + 2 * R, 0.0)
    near_c = (C[0] - R, 0.0)
    # two frames away from b (one counted), then at c: switched with no count carried over
    assert targets_of(snapper, [B, (2 * R, 0.0), near_c, out_of_c, out_of_c], targets) == ["b", "b", "c", "c", ""]


def test_the_nearest_of_several_in_reach_wins_whatever_their_order():
    for targets in ({"b": (0.0, 0.0), "c": (0.04, 0.0)}, {"c": (0.04, 0.0), "b": (0.0, 0.0)}):
        assert targets_of(sn.TargetSnapper(), [(0.015, 0.0)], targets) == ["b"]
        assert targets_of(sn.TargetSnapper(), [(0.025, 0.0)], targets) == ["c"]


def test_the_result_while_snapped_held_and_free():
    snapper = sn.TargetSnapper()
    snapped = snapper.update((0.03, 0.04), {"b": (0.01, 0.02)}, R)
    assert snapped.target == "b" and snapped.point == (0.01, 0.02)
    assert snapped.distance_m == pytest.approx(math.hypot(0.02, 0.02))
    assert isinstance(snapped.point[0], float) and isinstance(snapped.distance_m, float)
    held = snapper.update(None, {"b": (0.01, 0.02)}, R)
    assert held.target == "b" and held.point == (0.01, 0.02) and math.isnan(held.distance_m)
    free = sn.TargetSnapper().update((0.3, -0.2), {"b": B}, R)
    assert free.target == "" and free.point == (0.3, -0.2) and math.isnan(free.distance_m)
    assert isinstance(free.point[0], float)


def test_reset_forgets_the_target_and_the_counts():
    snapper = sn.TargetSnapper(sn.SnapParams(acquire_frames=2, hold_frames=1))
    assert targets_of(snapper, [B, B, None]) == ["", "b", "b"]
    snapper.reset()
    assert snapper.target == ""
    assert targets_of(snapper, [B, None, B, B]) == ["", "", "", "b"]
