"""A calibration profile (sender/calibration/profile.py) at its edges: the fade constants and the
profile's defaults, the user name's bounds, the pose weight by its formula, the blend of several
poses with its softened inverse-square weights, and the cut-off below which nothing is applied
(each one a mutant the behavioural calibration tests let through, bench/mutation.sh)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gazelink.sender.calibration import profile as pr
from gazelink.sender.calibration.fit import Correction, Model

SCALE = (0.25, 0.15)


def offset(dx: float, dy: float) -> Correction:
    return Correction(Model.OFFSET, ((dx, dy),), SCALE)


def test_the_constants_and_the_defaults():
    assert (pr.POSE_FADE_DISTANCE_M, pr.POSE_FADE_TURN_DEG, pr.POSE_BLEND_SOFTENING) == (0.3, 20.0, 0.05)
    p = pr.Profile("ann", offset(0.01, 0.0), 0.5, 0.3)
    assert (p.viewer_distance, p.yaw_deg, p.poses) == (0.65, 0.0, ())
    # so the default pose is where the correction applies in full
    assert p.pose_weight(0.65, 0.0) == 1.0


def test_profiles_and_their_poses_are_frozen():
    pose = pr.PoseCorrection("left", 0.65, 25.0, offset(0.0, 0.0))
    p = pr.Profile("ann", offset(0.01, 0.0), 0.5, 0.3, poses=(pose,))
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.viewer_distance = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        pose.yaw_deg = 0.0  # type: ignore[misc]


@pytest.mark.parametrize("user", ["", "a" * 65, "ann\x1f", "ann\x7f", "a\tb", "a\nb"])
def test_a_user_name_is_1_to_64_characters_without_control_characters(user):
    with pytest.raises(ValueError) as err:
        pr.Profile(user, offset(0.0, 0.0), 0.5, 0.3)
    assert str(err.value) == "user: 1 to 64 characters, no control characters"


def test_a_user_name_of_64_characters_or_of_any_script_is_kept():
    for user in ("a" * 64, "Zoë 🙂", "x"):
        assert pr.Profile(user, offset(0.0, 0.0), 0.5, 0.3).user == user


def test_the_pose_weight_is_a_gaussian_of_0_3_m_and_20_degrees_from_the_calibrated_pose():
    p = pr.Profile("ann", offset(0.01, 0.0), 0.5, 0.3, viewer_distance=0.7, yaw_deg=10.0)
    assert p.pose_weight(0.7, 10.0) == 1.0
    assert p.pose_weight(1.0, 10.0) == pytest.approx(math.exp(-1.0), rel=1e-12)
    assert p.pose_weight(0.4, 10.0) == pytest.approx(math.exp(-1.0), rel=1e-12)
    assert p.pose_weight(0.7, 30.0) == pytest.approx(math.exp(-1.0), rel=1e-12)
    assert p.pose_weight(0.7, -10.0) == pytest.approx(math.exp(-1.0), rel=1e-12)
    assert p.pose_weight(1.0, 30.0) == pytest.approx(math.exp(-2.0), rel=1e-12)


def test_two_poses_blend_with_softened_inverse_square_weights():
    """At 5° from the rest pose and 15° from "left": q² = 0.0625 and 0.5625, weights
    1 / (q² + 0.05)², the blend faded by the nearer pose's Gaussian."""
    rest, left = offset(0.01, 0.0), offset(-0.03, 0.02)
    p = pr.Profile("ann", rest, 0.5, 0.3, viewer_distance=0.65, yaw_deg=0.0,
                   poses=(pr.PoseCorrection("left", 0.65, 20.0, left),))
    point = np.array([0.05, -0.02])
    w_rest, w_left = 1.0 / (0.0625 + 0.05) ** 2, 1.0 / (0.5625 + 0.05) ** 2
    blend = (w_rest * np.array([0.01, 0.0]) + w_left * np.array([-0.03, 0.02])) / (w_rest + w_left)
    np.testing.assert_allclose(p.apply_at(point, 0.65, 5.0) - point, math.exp(-0.0625) * blend, rtol=1e-9)
    # many points at once, each the same
    points = np.array([[0.05, -0.02], [-0.1, 0.04]])
    np.testing.assert_allclose(p.apply_at(points, 0.65, 5.0) - points,
                               np.tile(math.exp(-0.0625) * blend, (2, 1)), rtol=1e-9)


def test_nothing_is_applied_only_once_the_fade_is_below_a_billionth():
    """q² = -ln(s) for a fade s: at 1.5e-9 the faded correction is still applied (1.5e-9 of it),
    at 0.5e-9 the point comes back as it was."""
    p = pr.Profile("ann", offset(1.0, -1.0), 0.5, 0.3, viewer_distance=0.65)
    point = np.array([0.05, -0.02])
    for fade, applied in ((1.5e-9, True), (0.5e-9, False)):
        yaw = pr.POSE_FADE_TURN_DEG * math.sqrt(-math.log(fade))
        shifted = p.apply_at(point, 0.65, yaw) - point
        if applied:
            np.testing.assert_allclose(shifted, [fade, -fade], rtol=1e-6)
        else:
            np.testing.assert_array_equal(shifted, [0.0, 0.0])
