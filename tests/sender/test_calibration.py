import math

import numpy as np
import pytest

from gazelink.protocol.layout import load_layout
from gazelink.sender.calibration import (POSE_INSTRUCTIONS, CalibrationError, CalibrationTarget, Correction, Model,
                                PoseCorrection, Profile, ProfileError, parse_targets, with_poses,
                                TargetList, TargetListError, fit_correction, identity, load_profile, load_targets,
                                metres_to_degrees, pairs_from_samples, parse_profile, profile_to_text,
                                save_profile, save_targets, standard_grid, targets_to_text)

DISPLAY = load_layout().site("a").display
W, H, D = DISPLAY.width, DISPLAY.height, DISPLAY.distance
SCALE = (W / 2, H / 2)
S = 1_000_000_000


def dense_grid(n: int = 15, m: int = 9) -> np.ndarray:
    xs, ys = np.meshgrid(np.linspace(-0.45 * W, 0.45 * W, n), np.linspace(-0.45 * H, 0.45 * H, m))
    return np.column_stack([xs.ravel(), ys.ravel()])


A = np.array([[1.08, 0.05], [-0.03, 0.93]])
B = np.array([0.02, -0.015])


def affine_distortion(true: np.ndarray) -> np.ndarray:
    """What an uncalibrated estimator reports for gaze at `true` (scaled, sheared, offset)."""
    return true @ A.T + B


def errors_deg(correction: Correction, distort) -> np.ndarray:
    truth = dense_grid()
    corrected = correction.apply(distort(truth))
    return metres_to_degrees(np.linalg.norm(corrected - truth, axis=1), D)


def test_the_standard_grid_is_nine_targets_inside_the_display():
    grid = standard_grid(W, H)
    pts = grid.points()
    assert pts.shape == (9, 2)
    np.testing.assert_allclose(pts[4], [0.0, 0.0])
    np.testing.assert_allclose(pts[0], [-0.4 * W, 0.4 * H])  # reading order: top left first
    assert np.all(np.abs(pts[:, 0]) < W / 2) and np.all(np.abs(pts[:, 1]) < H / 2)
    assert sorted(set(np.round(pts[:, 0], 9))) == pytest.approx([-0.4 * W, 0.0, 0.4 * W])
    starts = [t.start_s for t in grid.targets]
    assert starts == sorted(starts) and all(t.end_s - t.start_s == 2.0 for t in grid.targets)
    with pytest.raises(ValueError):
        standard_grid(W, H, margin=0.6)


def test_an_affine_distortion_is_recovered_to_well_under_a_tenth_of_a_degree():
    grid = standard_grid(W, H).points()
    clean = fit_correction(affine_distortion(grid), grid, SCALE)
    assert clean.model is Model.AFFINE
    assert errors_deg(clean, affine_distortion).max() < 1e-6
    # with the estimator's residual noise on each target's median (0.3 mm) it still holds
    rng = np.random.default_rng(2)
    noisy_est = affine_distortion(grid) + rng.normal(0, 0.0003, grid.shape)
    noisy = fit_correction(noisy_est, grid, SCALE)
    err = errors_deg(noisy, affine_distortion)
    assert err.max() < 0.1
    before = metres_to_degrees(np.linalg.norm(affine_distortion(dense_grid()) - dense_grid(), axis=1), D)
    assert before.mean() > 2.0  # the distortion was worth correcting
    assert noisy.loo_rms_m < 0.001 and noisy.n_points == 9


def test_a_quadratic_distortion_picks_the_quadratic_model():
    def bowl(p: np.ndarray) -> np.ndarray:
        u, v = p[:, 0] / SCALE[0], p[:, 1] / SCALE[1]
        return p + np.column_stack([0.02 * u * u - 0.01 * u * v, 0.015 * v * v + 0.01 * u * u]) + [0.005, 0.0]

    xs, ys = np.meshgrid(np.linspace(-0.4 * W, 0.4 * W, 5), np.linspace(-0.4 * H, 0.4 * H, 5))
    targets = np.column_stack([xs.ravel(), ys.ravel()])
    rng = np.random.default_rng(3)
    est = bowl(targets) + rng.normal(0, 0.0003, targets.shape)
    correction = fit_correction(est, targets, SCALE)
    assert correction.model is Model.POLY2
    # the inverse of a quadratic warp is only nearly quadratic: small residuals, largest at the corners
    err = errors_deg(correction, bowl)
    assert err.mean() < 0.1 and err.max() < 0.25
    affine_only = fit_correction(est, targets, SCALE, models=(Model.AFFINE,))
    assert errors_deg(affine_only, bowl).max() > 0.5


def test_a_pure_offset_with_noise_does_not_buy_a_bigger_model():
    grid = standard_grid(W, H).points()
    rng = np.random.default_rng(4)
    est = grid + [0.03, 0.01] + rng.normal(0, 0.002, grid.shape)
    correction = fit_correction(est, grid, SCALE)
    assert correction.model is Model.OFFSET
    np.testing.assert_allclose(correction.coefficients[0], [-0.03, -0.01], atol=0.002)


def test_too_few_or_bad_points_are_refused():
    with pytest.raises(CalibrationError):
        fit_correction(np.zeros((1, 2)), np.zeros((1, 2)), SCALE)
    with pytest.raises(CalibrationError):
        fit_correction(np.zeros((3, 2)), np.zeros((4, 2)), SCALE)
    with pytest.raises(CalibrationError):
        fit_correction(np.array([[0.0, np.nan], [0.1, 0.1], [0.0, 0.1]]), np.zeros((3, 2)), SCALE)
    # three points: only the offset model can be checked by leave-one-out
    three = np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]])
    assert fit_correction(three + 0.01, three, SCALE).model is Model.OFFSET


def test_pairs_from_samples_take_each_targets_median_after_it_settles():
    targets = standard_grid(W, H, dwell_s=1.0, settle_s=0.3)
    t = np.arange(0, 9.0, 1 / 30)
    truth = np.array([(targets.targets[min(int(ti), 8)].x, targets.targets[min(int(ti), 8)].y) for ti in t])
    est = affine_distortion(truth)
    est[(t % 1.0) < 0.2] = [0.2, -0.1]  # the saccade to the next target, still on the last one
    est[(t > 4.5) & (t < 4.7)] = np.nan  # a blink on the centre target
    est[(t > 7.0) & (t < 8.0)] = np.nan  # target 8 lost completely
    origin = 5 * S
    e, tr = pairs_from_samples(targets, origin + (t * S).astype(np.int64), est, origin_ns=origin)
    assert len(e) == 8
    np.testing.assert_allclose(tr, np.delete(targets.points(), 7, axis=0))
    np.testing.assert_allclose(e, affine_distortion(tr), atol=1e-12)


def test_profiles_round_trip(tmp_path):
    grid = standard_grid(W, H).points()
    correction = fit_correction(affine_distortion(grid), grid, SCALE)
    profile = Profile('Zoë "the tester" 🙂', correction, W, H, D)
    path = tmp_path / "zoe.toml"
    save_profile(path, profile)
    loaded = load_profile(path)
    assert loaded == profile
    probe = np.array([[0.1, -0.05], [-0.2, 0.1]])
    np.testing.assert_array_equal(loaded.apply(probe), profile.apply(probe))
    assert identity(SCALE).apply(probe) == pytest.approx(probe)


def test_target_lists_round_trip_and_are_checked(tmp_path):
    targets = standard_grid(W, H, dwell_s=1.5, settle_s=0.4)
    path = tmp_path / "targets.toml"
    save_targets(path, targets)
    assert load_targets(path) == targets
    text = targets_to_text(TargetList(W, H, (CalibrationTarget(0.5, 0.0, 0.0, 1.0),)))  # off the screen
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(TargetListError, match=r"bad\.toml: target\[0\]\.x"):
        load_targets(bad)
    bad.write_text(targets_to_text(targets).replace("end_s = 1.5", "end_s = -1.0", 1))
    with pytest.raises(TargetListError, match=r"bad\.toml: target\[0\]\.end_s"):
        load_targets(bad)
    with pytest.raises(TargetListError, match=r"missing\.toml: no such file"):
        load_targets(tmp_path / "missing.toml")
    bad.write_text(targets_to_text(targets).replace("start_s = ", "strat_s = ", 1))
    with pytest.raises(TargetListError, match=r"bad\.toml: target\[0\]\.strat_s: unknown key"):
        load_targets(bad)


GOOD = profile_to_text(Profile("ann", fit_correction(affine_distortion(standard_grid(W, H).points()),
                                                     standard_grid(W, H).points(), SCALE), W, H, D))


@pytest.mark.parametrize("damage, message", [
    (lambda s: s[: len(s) // 2] + "[[[", "not valid TOML"),
    (lambda s: s.replace('"gazelink-calibration"', '"something-else"'), "format"),
    (lambda s: s.replace("version = 2", "version = 3"), "version 3 is not supported"),
    (lambda s: s.replace('model = "affine"', 'model = "spline"'), "correction.model"),
    (lambda s: s.replace('model = "affine"', 'model = "poly2"'), "correction.coefficients"),
    (lambda s: s.replace("display_width = ", "display_width = nan #"), "display_width"),
    (lambda s: s.replace('user = "ann"', 'user = ""'), "user"),
    (lambda s: s.split("[correction]")[0], "correction: missing"),
    (lambda s: s.replace("ridge = ", "rigde = "), "correction.rigde: unknown key (correction takes model, scale"),
    (lambda s: s.replace('user = "ann"', 'user = "ann"\ncolour = "red"'), "colour: unknown key (the file takes"),
    (lambda s: s.replace('user = "ann"', "user = 5"), "user: expected a string, got an integer (5)"),
    (lambda s: s.replace("n_points = ", "n_points = 1.5 #"), "correction.n_points: expected an integer"),
    # version 1 has no head pose of its own: a yaw there is a mistake, not data
    (lambda s: s.replace("version = 2", "version = 1"), "yaw_deg: unknown key"),
])
def test_damaged_profiles_raise_profile_error_naming_the_file(tmp_path, damage, message):
    path = tmp_path / "ann.toml"
    path.write_text(damage(GOOD), encoding="utf-8")
    with pytest.raises(ProfileError) as err:
        load_profile(path)
    assert str(err.value).startswith(f"{path}: ") and message in str(err.value)


def test_unreadable_profiles_raise_profile_error(tmp_path):
    with pytest.raises(ProfileError, match="no such file"):
        load_profile(tmp_path / "nobody.toml")
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ProfileError, match=r"binary\.toml: not UTF-8"):
        load_profile(binary)
    with pytest.raises(ProfileError, match="is a directory"):
        load_profile(tmp_path)
    assert parse_profile(GOOD, "x.toml").user == "ann"


def test_degrees_and_metres():
    assert metres_to_degrees(D * math.tan(math.radians(1.0)), D) == pytest.approx(1.0)


def test_the_correction_applies_in_full_at_the_calibration_pose_and_fades_away_from_it():
    grid = standard_grid(W, H).points()
    profile = Profile("ann", fit_correction(affine_distortion(grid), grid, SCALE), W, H, D)
    probe = affine_distortion(np.array([[0.1, -0.05], [-0.2, 0.1]]))
    assert profile.pose_weight(D, 0.0) == 1.0
    np.testing.assert_allclose(profile.apply_at(probe, D, 0.0), profile.apply(probe))
    # nearer or farther, turned either way: less of the correction, the more the farther off
    weights = [profile.pose_weight(D + dd, turn) for dd, turn in ((0.1, 0.0), (0.0, 10.0), (0.3, 20.0), (0.8, 40.0))]
    assert all(0.0 < w < 1.0 for w in weights) and weights[2] < min(weights[:2]) and weights[3] < 0.01
    assert profile.pose_weight(D - 0.1, 0.0) == pytest.approx(weights[0])
    half_way = profile.apply_at(probe, D + 0.3, 20.0)
    w = profile.pose_weight(D + 0.3, 20.0)
    np.testing.assert_allclose(half_way, probe + w * (profile.apply(probe) - probe))
    np.testing.assert_allclose(profile.apply_at(probe, D + 2.0, 60.0), probe, atol=1e-9)


def offset(dx: float, dy: float) -> Correction:
    return Correction(Model.OFFSET, ((dx, dy),), SCALE)


def test_further_poses_follow_the_grid_five_targets_each_after_a_pause():
    grid = standard_grid(W, H, dwell_s=2.0)
    full = with_poses(grid, ("left", "near"), pause_s=3.0)
    assert full.targets[:9] == grid.targets and full.poses() == ("", "left", "near")
    left = full.subset("left").targets
    assert len(left) == 5 and all(t.pose == "left" for t in left)
    assert left[0].start_s == pytest.approx(grid.targets[-1].end_s + 3.0)
    assert (left[0].x, left[0].y) == (0.0, 0.0)
    assert {(t.x, t.y) for t in left[1:]} == {(g.x, g.y) for g in (grid.targets[i] for i in (0, 2, 6, 8))}
    assert full.subset("near").targets[0].start_s == pytest.approx(left[-1].end_s + 3.0)
    assert set(POSE_INSTRUCTIONS) == {"left", "right", "near", "far"}
    with pytest.raises(ValueError):
        with_poses(grid, (" left",))
    # the labels survive the file
    assert parse_targets(targets_to_text(full)) == full


def test_a_bad_pose_label_in_a_target_list_is_refused():
    text = targets_to_text(with_poses(standard_grid(W, H), ("left",))).replace('pose = "left"', "pose = 3", 1)
    with pytest.raises(TargetListError, match=r"target\[9\]\.pose"):
        parse_targets(text, "t.toml")


def test_profiles_with_several_poses_round_trip_and_version_1_still_reads(tmp_path):
    profile = Profile("ann", offset(0.01, -0.02), W, H, 0.65, 2.0,
                      (PoseCorrection("left", 0.66, 25.0, offset(-0.03, 0.0)),
                       PoseCorrection("far", 1.0, 0.0, offset(0.0, 0.04))))
    path = tmp_path / "ann.toml"
    save_profile(path, profile)
    assert load_profile(path) == profile
    v1 = "\n".join(line for line in profile_to_text(Profile("ann", offset(0.01, -0.02), W, H, 0.65)).splitlines()
                   if not line.startswith("yaw_deg")).replace("version = 2", "version = 1")
    old = parse_profile(v1)
    assert old.poses == () and old.yaw_deg == 0.0 and old.correction == offset(0.01, -0.02)
    bad = profile_to_text(profile).replace("yaw_deg = 25.0", "yaw_deg = 125.0")
    with pytest.raises(ProfileError, match=r"pose\[0\]\.yaw_deg"):
        parse_profile(bad, "ann.toml")


def test_several_poses_each_rule_at_their_own_and_blend_between():
    rest, left, far = offset(0.01, 0.0), offset(-0.03, 0.0), offset(0.0, 0.04)
    profile = Profile("ann", rest, W, H, 0.65, 0.0,
                      (PoseCorrection("left", 0.65, 25.0, left), PoseCorrection("far", 1.0, 0.0, far)))
    p = np.array([0.05, -0.02])

    def shift(distance: float, yaw: float) -> np.ndarray:
        return profile.apply_at(p, distance, yaw) - p

    np.testing.assert_allclose(shift(0.65, 0.0), (0.01, 0.0), atol=5e-4)   # each pose: its own, nearly alone
    np.testing.assert_allclose(shift(0.65, 25.0), (-0.03, 0.0), atol=5e-4)
    np.testing.assert_allclose(shift(1.0, 0.0), (0.0, 0.04), atol=5e-4)
    mid = shift(0.65, 12.5)  # half-way between the rest pose and "left": their mean, a little faded
    assert mid[0] == pytest.approx(0.5 * (0.01 - 0.03) * math.exp(-(12.5 / 20.0) ** 2), abs=2e-3)
    np.testing.assert_allclose(shift(0.65, -80.0), (0.0, 0.0), atol=1e-4)  # far from all: none
    # one pose only: as before, its correction times pose_weight
    single = Profile("ann", rest, W, H, 0.65)
    w = single.pose_weight(0.75, 10.0)
    np.testing.assert_allclose(single.apply_at(p, 0.75, 10.0) - p, (0.01 * w, 0.0))
