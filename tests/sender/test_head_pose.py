"""Head pose: exact on projected model points, close on our avatar rendered at known poses, and the
camera → display → room chain of frames."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from tests.support import clips
from gazelink.camera_sim import head_rotation
from gazelink.receiver.animation import quat_to_matrix
from gazelink.sender.camera_config import CameraConfig, camera_pose_in_display, camera_pose_in_room
from gazelink.sender.head_pose import (
    FACE_MODEL,
    MESH_FACE,
    MODEL_INDICES,
    MODEL_POINTS_M,
    CameraPose,
    HeadPoseEstimator,
    PoseParams,
    head_yaw_deg,
    matrix_to_quaternion,
    rotation_angle_deg,
    yaw_pitch_roll_deg,
)
from tests.sender.closed_loop import CAMERA, REST, landmarker, layout, sim  # noqa: F401


def project_model(pose: CameraPose, camera: CameraConfig, table=FACE_MODEL) -> np.ndarray:
    """(468, 3) landmarks where only the model's points are set (the rest NaN, unused)."""
    rvec, _ = cv2.Rodrigues(pose.rotation)
    points = np.array([row[1:] for row in table]) / 1000.0
    px, _ = cv2.projectPoints(points, rvec, pose.translation, camera.matrix(), camera.dist_coeffs())
    lm = np.full((468, 3), np.nan)
    lm[:, :2] = 0.0
    lm[[row[0] for row in table], :2] = px.reshape(-1, 2)
    return lm


def test_quaternion_round_trip_matches_the_receivers_convention():
    rng = np.random.default_rng(0)
    for _ in range(50):
        rot, _ = cv2.Rodrigues(rng.normal(0, 1.5, 3))
        q = matrix_to_quaternion(rot)
        assert abs(np.linalg.norm(q) - 1) < 1e-9 and q[0] >= 0
        assert np.allclose(quat_to_matrix(q), rot, atol=1e-9)


def test_yaw_pitch_roll_inverts_the_simulators_head_rotation(layout):
    site = layout.site("a")
    for yaw, pitch, roll in ((0, 0, 0), (30, -10, 5), (-35, 12, -8)):
        rel = site.seat.head_rotation.T @ head_rotation(site, yaw, pitch, roll)
        assert np.allclose(yaw_pitch_roll_deg(rel), (yaw, pitch, roll), atol=1e-9)


def test_default_camera_sits_above_the_screen_and_looks_at_the_viewer(layout):
    site = layout.site("a")
    pos, rot = camera_pose_in_display(CameraConfig(), site.display)
    assert np.allclose(pos, (0.0, site.display.height / 2 + 0.01, 0.0))
    assert np.allclose(rot[:, 2], (0, 0, 1)) and np.allclose(rot[:, 0], (-1, 0, 0))  # unmirrored
    _, tilted = camera_pose_in_display(CameraConfig(pitch_deg=12.0), site.display)
    assert tilted[1, 2] < 0  # tilted down towards the seated eyes
    room_pos, room_rot = camera_pose_in_room(CameraConfig(), site)
    centre, d_rot = site.display_pose()
    assert np.allclose(room_pos, centre + d_rot @ pos) and np.allclose(room_rot, d_rot @ rot)


def test_pose_is_exact_on_projected_model_points(layout):
    site = layout.site("a")
    est = HeadPoseEstimator(CAMERA, site)
    rng = np.random.default_rng(1)
    for _ in range(10):
        rot, _ = cv2.Rodrigues(rng.normal(0, 0.3, 3))
        facing = np.diag([1.0, -1.0, -1.0]) @ rot  # upright, facing the camera, turned a little
        truth = CameraPose(facing, np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1),
                                             rng.uniform(0.5, 1.5)]), 0.0)
        got = est.camera_pose(project_model(truth, CAMERA))
        assert got is not None
        assert rotation_angle_deg(got.rotation, truth.rotation) < 0.05
        assert np.linalg.norm(got.translation - truth.translation) < 1e-4
        assert got.reprojection_px < 0.01


def test_the_face_model_is_a_parameter(layout):
    """PoseParams.face_model is the table solved against: landmarks projected from MESH_FACE are
    exact with it and not with the default (whose nose is shallower)."""
    truth = CameraPose(np.diag([1.0, -1.0, -1.0]) @ cv2.Rodrigues(np.array([0.05, 0.4, 0.0]))[0],
                       np.array([0.02, -0.03, 0.7]), 0.0)
    lm = project_model(truth, CAMERA, MESH_FACE)
    mesh = HeadPoseEstimator(CAMERA, layout.site("a"), PoseParams(face_model=MESH_FACE)).camera_pose(lm)
    default = HeadPoseEstimator(CAMERA, layout.site("a")).camera_pose(lm)
    assert mesh is not None and default is not None
    assert rotation_angle_deg(mesh.rotation, truth.rotation) < 0.05 and mesh.reprojection_px < 0.01
    assert rotation_angle_deg(default.rotation, truth.rotation) > 1.0 and default.reprojection_px > 0.5
    with pytest.raises(ValueError):
        PoseParams(face_model=FACE_MODEL[:3])


def test_the_mesh_face_is_left_right_symmetric_with_the_eye_corners_where_the_default_has_them():
    """MESH_FACE is mirrored about x = 0 (bench/fit_face_model.py), in FACE_MODEL's order, and its
    eye corners' centroid is FACE_MODEL's (the gaze's eyeball centres keep their place)."""
    rows = {row[0]: np.array(row[1:]) for row in MESH_FACE}
    for right, left in ((33, 263), (133, 362), (61, 291)):
        assert np.allclose(rows[right] * (-1, 1, 1), rows[left])
    assert all(rows[i][0] == 0.0 for i in (168, 6, 1, 2))
    assert [row[0] for row in MESH_FACE] == [row[0] for row in FACE_MODEL]
    corners = [0, 1, 2, 3]
    assert np.allclose(np.array([r[1:] for r in MESH_FACE])[corners].mean(axis=0),
                       np.array([r[1:] for r in FACE_MODEL])[corners].mean(axis=0))


@pytest.mark.parametrize("distance", [0.65, 1.0])
def test_the_mesh_face_does_not_over_turn_a_turned_head(sim, landmarker, layout, distance):
    """Our avatar rendered turned 25° each way: MESH_FACE gives the display-frame yaw within 3°
    (median of three gaze points) and under 0.7× FACE_MODEL's error, whose shallow nose over-turns
    it (2–6° here; bench_head_pose.py --turns)."""
    site = layout.site("a")
    _, d_rot = site.display_pose()
    tables = {"mesh": PoseParams(face_model=MESH_FACE), "average": PoseParams()}
    for yaw in (-25.0, 25.0):
        errors: dict[str, list[float]] = {name: [] for name in tables}
        shots = [clips.look_at_screen(site, (0.0, 0.03, distance), p, yaw_deg=yaw)
                 for p in ((-0.15, 0.05), (0.0, 0.0), (0.15, -0.05))]
        for frame, shot in clips.render(sim, shots):
            face = landmarker.estimate(frame).face
            assert face is not None
            true_yaw = head_yaw_deg(d_rot.T @ head_rotation(site, shot.yaw_deg))
            for name, params in tables.items():
                head = HeadPoseEstimator(CAMERA, site, params).estimate(face.landmarks)
                assert head is not None
                errors[name].append(head_yaw_deg(head.display.rotation) - true_yaw)
        mesh, average = (abs(float(np.median(errors[name]))) for name in tables)
        assert mesh < 3.0 and mesh < 0.7 * average, (yaw, errors)


def test_bad_landmarks_give_no_pose(layout):
    est = HeadPoseEstimator(CAMERA, layout.site("a"))
    assert est.camera_pose(np.full((468, 3), np.nan)) is None
    # a face seen from behind (the model mirrored in depth) is not a pose to publish
    truth = CameraPose(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 0.7]), 0.0)
    lm = project_model(truth, CAMERA)
    scrambled = lm.copy()
    scrambled[MODEL_INDICES, :2] = lm[MODEL_INDICES[::-1], :2]
    assert est.camera_pose(scrambled) is None


@pytest.mark.parametrize("yaw", [-30.0, 0.0, 30.0])
def test_pose_is_recovered_on_rendered_frames(sim, landmarker, layout, yaw):
    """Our avatar rendered at a known pose: the head's yaw within 6°, the eye midpoint within
    1.5 cm across and 8 % in distance (the face mesh on a CG face is good, not perfect)."""
    site = layout.site("a")
    eye_display = (0.03, 0.05, 0.70)
    shot = clips.look_at_screen(site, eye_display, (0.05, 0.0), yaw_deg=yaw)
    frame = next(clips.render(sim, [shot]))[0]
    face = landmarker.estimate(frame).face
    assert face is not None
    head = HeadPoseEstimator(CAMERA, site).estimate(face.landmarks)
    assert head is not None
    rel = site.seat.head_rotation.T @ head.room.rotation
    got_yaw, got_pitch, got_roll = yaw_pitch_roll_deg(rel)
    assert abs(got_yaw - yaw) < 6.0 and abs(got_pitch) < 8.0 and abs(got_roll) < 4.0
    err = head.display.position - np.asarray(eye_display)
    assert math.hypot(err[0], err[1]) < 0.015
    assert abs(err[2]) < 0.08 * eye_display[2]
    msg = head.message()
    assert np.allclose(quat_to_matrix(msg.orientation), head.room.rotation, atol=1e-6)
    assert np.allclose(msg.position, head.room.position)


def _noisy_sequence(n: int, seed: int) -> list[np.ndarray]:
    """Landmarks of a head turning a little each frame, with a pixel of noise (the model points only)."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        rot, _ = cv2.Rodrigues(np.array([0.05 * math.sin(k / 5), 0.3 * math.sin(k / 7), 0.04 * k / n]))
        pose = CameraPose(np.diag([1.0, -1.0, -1.0]) @ rot, np.array([0.03, -0.02, 0.6 + 0.01 * k]), 0.0)
        lm = project_model(pose, CAMERA)
        lm[MODEL_INDICES, :2] += rng.normal(0.0, 1.0, (len(MODEL_INDICES), 2))
        out.append(lm)
    return out


def test_a_warm_started_pose_is_the_one_solved_from_scratch(layout):
    """Each frame starts from the last frame's rotation (Newton steps on SQPnP's objective), and
    gets what a fresh estimator (OpenCV's SQPnP, polished) gets for that frame alone."""
    site = layout.site("a")
    warm = HeadPoseEstimator(CAMERA, site)
    for lm in _noisy_sequence(20, 3):
        got = warm.camera_pose(lm)
        fresh = HeadPoseEstimator(CAMERA, site)
        cold = fresh.camera_pose(lm)
        assert got is not None and cold is not None and fresh.cold_solves == 1 and fresh.warm_solves == 0
        assert np.abs(got.rotation - cold.rotation).max() < 1e-6
        assert np.abs(got.translation - cold.translation).max() < 1e-6
        assert got.reprojection_px == pytest.approx(cold.reprojection_px, abs=1e-4)
    assert warm.cold_solves == 1 and warm.warm_solves == 19


def test_the_polished_pose_fits_at_least_as_well_as_opencvs_sqpnp(layout):
    """The object-space error at the answer is never above that at OpenCV's own SQPnP answer
    (which stops its iterations earlier)."""
    from gazelink.sender.head_pose import PoseSolver

    est = HeadPoseEstimator(CAMERA, layout.site("a"))
    for lm in _noisy_sequence(10, 4):
        pts = np.ascontiguousarray(lm[MODEL_INDICES, :2])
        got = est.camera_pose(lm)
        _, rvec, _ = cv2.solvePnP(MODEL_POINTS_M, pts, CAMERA.matrix(), CAMERA.dist_coeffs(),
                                  flags=cv2.SOLVEPNP_SQPNP)
        solver = PoseSolver(est._rays(pts), est.face)
        theirs = cv2.Rodrigues(rvec)[0].reshape(9)
        assert got is not None
        ours = got.rotation.reshape(9)
        assert ours @ solver.omega @ ours <= theirs @ solver.omega @ theirs * (1 + 1e-9)


def test_a_jump_or_a_reset_solves_from_scratch(layout):
    site = layout.site("a")
    est = HeadPoseEstimator(CAMERA, site)
    first = _noisy_sequence(1, 5)[0]
    turned = CameraPose(np.diag([1.0, -1.0, -1.0]) @ cv2.Rodrigues(np.array([0.0, 0.6, 0.0]))[0],
                        np.array([0.0, 0.0, 0.7]), 0.0)
    assert est.camera_pose(first) is not None
    got = est.camera_pose(project_model(turned, CAMERA))  # 34° on: not trusted to the warm start
    assert got is not None and rotation_angle_deg(got.rotation, turned.rotation) < 1e-4
    assert est.cold_solves == 2 and est.warm_solves == 0
    est.reset()
    assert est.camera_pose(first) is not None and est.cold_solves == 3
