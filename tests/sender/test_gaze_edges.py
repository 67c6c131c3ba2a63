"""Gaze-ray geometry at its edges: the eye model's defaults and each check on both sides of its
bound with its own words, rays and back-projection by hand, the sphere's tangent, the aperture
anchor per axis and per eye, the misses counted, the plausibility margins, the far eye's fade and
the screen plane's edges (each one a mutant the behavioural gaze tests let through,
bench/mutation.sh)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gazelink.sender import gaze as gz
from gazelink.sender.camera_config import CameraConfig
from gazelink.sender.head_pose import CameraPose

#: A camera with distinct focal lengths and an off-centre principal point, no distortion.
CAM = CameraConfig(fx=500.0, fy=400.0, cx=300.0, cy=200.0)


def turned(yaw_deg: float, pitch_deg: float = 0.0, t=(0.03, -0.02, 0.6)) -> CameraPose:
    """A head facing the camera (head x → camera x, y up → camera -y, z forward → camera -z), turned."""
    y, p = math.radians(yaw_deg), math.radians(pitch_deg)
    yaw = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
    pitch = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    return CameraPose(np.diag([1.0, -1.0, -1.0]) @ yaw @ pitch, np.asarray(t, np.float64), 0.0)


def project(p: np.ndarray) -> np.ndarray:
    """A camera-frame point's pixel in CAM (pinhole)."""
    return np.array([CAM.fx * p[0] / p[2] + CAM.cx, CAM.fy * p[1] / p[2] + CAM.cy])


def test_the_eye_models_defaults():
    assert dataclasses.asdict(gz.EyeModel()) == {
        "centres": ((0.0315, 0.0, 0.0), (-0.0315, 0.0, 0.0)), "iris_depth": 0.0105,
        "aperture_offset": (0.0, 0.0015, -0.004), "anchor_weight": 0.5, "anchor_weight_vertical": 0.75,
        "aperture_follow": (0.0, 0.0), "aperture_parallax": (0.0, 0.0),
    }
    # the lid-aperture model is opt-in: its held-out constants (bench/fit_lid_model.py) differ only there
    lid = dataclasses.asdict(gz.LID_MODEL)
    assert {k: v for k, v in lid.items() if v != dataclasses.asdict(gz.EyeModel())[k]} == {
        "aperture_offset": (0.0, 0.0008, -0.004), "aperture_follow": (0.3, 0.0), "aperture_parallax": (0.003, 0.007)}
    # the model refitted for MESH_FACE's poses (bench/fit_eye_model.py), opt-in too
    mesh = dataclasses.asdict(gz.MESH_EYE_MODEL)
    assert {k: v for k, v in mesh.items() if v != dataclasses.asdict(gz.EyeModel())[k]} == {
        "iris_depth": 0.0125, "aperture_offset": (0.0, 0.0025, -0.004), "anchor_weight": 0.375,
        "anchor_weight_vertical": 0.625, "aperture_parallax": (0.001, 0.0)}
    a = gz.EyeModel().centres_array()
    assert a.dtype == np.float64 and a.tolist() == [[0.0315, 0.0, 0.0], [-0.0315, 0.0, 0.0]]
    assert gz.FAR_EYE_FADE_DEG == (10.0, 30.0) and gz.FAR_EYE_MIN_WEIGHT == 0.02
    for cls in (gz.EyeModel, gz.Ray, gz.EyeRays):
        assert cls.__dataclass_params__.frozen, cls
    assert gz.EyeRays(None, None).misses == 0


REFUSALS = [
    ({"iris_depth": 0.0029}, "iris_depth must be within 3 .. 20 mm"),
    ({"iris_depth": 0.0201}, "iris_depth must be within 3 .. 20 mm"),
    ({"anchor_weight": -0.01}, "anchor weights must be within 0 .. 1"),
    ({"anchor_weight": 1.01}, "anchor weights must be within 0 .. 1"),
    ({"anchor_weight_vertical": -0.01}, "anchor weights must be within 0 .. 1"),
    ({"anchor_weight_vertical": 1.01}, "anchor weights must be within 0 .. 1"),
    ({"aperture_offset": (0.0201, 0.0, 0.0)}, "aperture_offset: at most 20 mm in each axis"),
    ({"aperture_offset": (0.0, -0.0201, 0.0)}, "aperture_offset: at most 20 mm in each axis"),
    ({"aperture_offset": (0.0, 0.0, 0.0201)}, "aperture_offset: at most 20 mm in each axis"),
]


@pytest.mark.parametrize("kw,message", REFUSALS)
def test_an_eye_model_out_of_range_is_refused_in_its_own_words(kw, message):
    with pytest.raises(ValueError) as err:
        gz.EyeModel(**kw)
    assert str(err.value) == message


@pytest.mark.parametrize("kw", [{"iris_depth": 0.003}, {"iris_depth": 0.02}, {"anchor_weight": 0.0},
                                {"anchor_weight": 1.0, "anchor_weight_vertical": 0.0}, {"anchor_weight_vertical": 1.0},
                                {"aperture_offset": (0.02, -0.02, 0.02)}])
def test_an_eye_model_on_its_bounds_is_accepted(kw):
    m = gz.EyeModel(**kw)
    assert all(getattr(m, k) == v for k, v in kw.items())


def test_a_ray_by_hand():
    r = gz.Ray(np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.6, 0.8]))
    assert r.at(0.0).tolist() == [1.0, 2.0, 3.0] and r.at(2.0) == pytest.approx([1.0, 3.2, 4.6])
    quarter = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    moved = r.transformed(np.array([10.0, 0.0, 0.0]), quarter)
    assert moved.origin == pytest.approx([8.0, 1.0, 3.0]) and moved.direction == pytest.approx([-0.6, 0.0, 0.8])


def test_pixel_rays_without_distortion_by_hand():
    px = np.array([[300.0, 200.0], [300.0 + 50.0, 200.0 - 80.0]])  # the centre; (0.1, -0.2) on the z = 1 plane
    rays = gz.pixel_rays(CAM, px)
    assert rays.shape == (2, 3)
    assert rays[0] == pytest.approx([0.0, 0.0, 1.0])
    assert rays[1] == pytest.approx(np.array([0.1, -0.2, 1.0]) / math.sqrt(1.05))
    assert gz.pixel_rays(CAM, np.array([350.0, 120.0])) == pytest.approx(rays[1:])  # one pixel, flat


def test_pixel_rays_remove_the_lens_distortion():
    distorted = CameraConfig(fx=500.0, fy=400.0, cx=300.0, cy=200.0, distortion=(0.2, 0.0, 0.0, 0.0))
    # a point at (0.2, 0.1) on the z = 1 plane: r² = 0.05, pushed out by 1 + 0.2·r² = 1.01
    px = np.array([[300.0 + 500.0 * 0.2 * 1.01, 200.0 + 400.0 * 0.1 * 1.01]])
    assert gz.pixel_rays(distorted, px)[0] == pytest.approx(np.array([0.2, 0.1, 1.0]) / math.sqrt(1.05), abs=1e-6)


def test_a_ray_tangent_to_the_sphere_hits_it():
    point, hit = gz.sphere_point(np.array([0.0, 0.0, 1.0]), np.array([0.01, 0.0, 1.0]), 0.01)
    assert hit and point == pytest.approx([0.0, 0.0, 1.0])


def test_the_sphere_point_is_the_near_intersection_and_a_miss_is_pushed_onto_the_sphere():
    d = np.array([0.0, 0.6, 0.8])
    point, hit = gz.sphere_point(d, np.array([0.0, 0.6, 0.8]) * 2.0, 0.5)
    assert hit and point == pytest.approx(d * 1.5)
    # a miss: the closest point (0, 0, 1) pushed 2 cm → 1 cm from the centre, towards the ray
    point, hit = gz.sphere_point(np.array([0.0, 0.0, 1.0]), np.array([0.02, 0.0, 1.0]), 0.01)
    assert not hit and point == pytest.approx([0.01, 0.0, 1.0])


def test_without_apertures_or_weights_the_centres_are_the_head_poses():
    pose = turned(20.0)
    model = gz.EyeModel()
    head = pose.to_camera(model.centres_array())
    np.testing.assert_allclose(gz.eyeball_centres(pose, CAM, model), head)
    ring = np.array([[300.0, 200.0], [310.0, 202.0]])
    still = gz.EyeModel(anchor_weight=0.0, anchor_weight_vertical=0.0)
    np.testing.assert_allclose(gz.eyeball_centres(pose, CAM, still, ring, ring), head)


def aperture_case(pose: CameraPose, model: gz.EyeModel, eye: int, shift_head: np.ndarray):
    """Lid contour pixels whose centroid is where the anchor model puts the aperture of an eyeball
    moved by `shift_head` (head frame) from the head pose's centre, at the head pose's depth for
    that aperture; returns (pixels, the moved centre)."""
    mirror = np.array([1.0, 1.0, 1.0]) if eye == 0 else np.array([-1.0, 1.0, 1.0])
    offset = np.asarray(model.aperture_offset) * mirror
    centre_head = model.centres_array()[eye]
    depth = pose.to_camera(centre_head - offset)[2]
    aperture = pose.to_camera(centre_head + shift_head - offset)
    aperture = aperture * (depth / aperture[2])  # the same pixel, at the head pose's depth
    centroid_px = project(aperture)
    ring = centroid_px + np.array([[6.0, 1.0], [-6.0, -1.0], [2.0, 3.0], [-2.0, -3.0]])
    return ring, aperture + pose.rotation @ offset


@pytest.mark.parametrize("eye", [0, 1])
def test_an_anchored_centre_lies_the_aperture_offset_from_the_lid_centroid(eye):
    pose = turned(15.0, pitch_deg=-8.0)
    # the defaults: the lid centroid a fixed point of the head (no following, no parallax)
    model = gz.EyeModel(anchor_weight=1.0, anchor_weight_vertical=1.0, aperture_offset=(0.002, 0.0015, -0.004))
    ring, moved = aperture_case(pose, model, eye, np.array([0.002, -0.003, 0.0]))
    args = (ring, None) if eye == 0 else (None, ring)
    centres = gz.eyeball_centres(pose, CAM, model, *args)
    np.testing.assert_allclose(centres[eye], moved, atol=1e-12)
    other = 1 - eye
    np.testing.assert_allclose(centres[other], pose.to_camera(model.centres_array())[other], atol=1e-15)


def test_the_anchor_weights_blend_per_head_axis():
    pose = turned(-12.0, pitch_deg=5.0)
    weights = (0.5, 0.75)
    model = gz.EyeModel(anchor_weight=weights[0], anchor_weight_vertical=weights[1])
    full = gz.EyeModel(anchor_weight=1.0, anchor_weight_vertical=1.0)
    left, _ = aperture_case(pose, model, 0, np.array([0.003, -0.002, 0.0]))
    right, _ = aperture_case(pose, model, 1, np.array([-0.001, 0.002, 0.0]))
    head = pose.to_camera(model.centres_array())
    anchored = gz.eyeball_centres(pose, CAM, full, left, right)
    blended = gz.eyeball_centres(pose, CAM, model, left, right)
    for i in range(2):
        shift = pose.rotation.T @ (anchored[i] - head[i])  # head frame
        want = head[i] + pose.rotation @ (shift * [weights[0], weights[1], weights[1]])
        np.testing.assert_allclose(blended[i], want, atol=1e-12)
        assert np.all(np.abs(shift[:2]) > 1e-4)  # the shift is there in x and y


def test_eye_rays_run_from_each_centre_through_its_iris_and_count_the_misses():
    pose = turned(0.0)
    model = gz.EyeModel(anchor_weight=0.0, anchor_weight_vertical=0.0)
    centres = pose.to_camera(model.centres_array())
    looks = [np.array([0.1, 0.05, -1.0]), np.array([-0.05, 0.0, -1.0])]
    looks = [v / np.linalg.norm(v) for v in looks]
    iris = [project(c + model.iris_depth * v) for c, v in zip(centres, looks, strict=True)]
    rays = gz.eye_rays(pose, CAM, iris[0], iris[1], model)
    assert rays.misses == 0
    for ray, c, v in zip((rays.left, rays.right), centres, looks, strict=True):
        np.testing.assert_allclose(ray.origin, c, atol=1e-15)
        np.testing.assert_allclose(ray.direction, v, atol=1e-9)
        assert np.linalg.norm(ray.direction) == pytest.approx(1.0)
    # irises far off both eyes: both back-projections miss
    far_off = gz.eye_rays(pose, CAM, np.array([0.0, 0.0]), np.array([600.0, 400.0]), model)
    assert far_off.misses == 2
    one = gz.eye_rays(pose, CAM, iris[0], np.array([600.0, 400.0]), model)
    assert one.misses == 1 and one.right is not None
    assert gz.eye_rays(pose, CAM, None, None, model) == gz.EyeRays(None, None, 0)
    # the default model is the one taken
    assert gz.eye_rays(pose, CAM, iris[0], None).left.origin == pytest.approx(
        gz.eye_rays(pose, CAM, iris[0], None, gz.EyeModel()).left.origin)


def test_eye_rays_anchor_on_the_apertures_given():
    pose = turned(10.0)
    model = gz.EyeModel(anchor_weight=1.0, anchor_weight_vertical=1.0)  # the defaults: a fixed point
    ring, moved = aperture_case(pose, model, 1, np.array([0.002, 0.001, 0.0]))
    iris = project(moved + np.array([0.0, 0.0, -model.iris_depth]))
    rays = gz.eye_rays(pose, CAM, None, iris, model, aperture_right_px=ring)
    np.testing.assert_allclose(rays.right.origin, moved, atol=1e-12)
    np.testing.assert_allclose(rays.right.direction, [0.0, 0.0, -1.0], atol=1e-9)
    ring_l, moved_l = aperture_case(pose, model, 0, np.array([-0.002, 0.0, 0.0]))
    rays = gz.eye_rays(pose, CAM, project(moved_l + [0.0, 0.0, -model.iris_depth]), None, model,
                       aperture_left_px=ring_l)
    np.testing.assert_allclose(rays.left.origin, moved_l, atol=1e-12)


LIDS = np.array([[100, 50], [110, 54], [120, 56], [130, 54], [140, 50], [130, 44], [120, 42], [110, 44]], float)


def test_plausible_eye_margins():
    # width 40, height 14: 4 px either side, 8 px above and below
    for iris in ([96.0, 49.0], [144.0, 49.0], [120.0, 34.0], [120.0, 64.0]):
        assert gz.plausible_eye(LIDS, np.array(iris)), iris
    for iris in ([95.9, 49.0], [144.1, 49.0], [120.0, 33.9], [120.0, 64.1]):
        assert not gz.plausible_eye(LIDS, np.array(iris)), iris
    assert gz.plausible_eye(np.column_stack([LIDS, np.ones(len(LIDS))]), np.array([120.0, 49.0]))


def test_plausible_eye_refuses_a_tiny_round_or_broken_contour():
    assert not gz.plausible_eye(np.array([[0.0, 0.0], [1.0, 0.5]]), np.array([0.5, 0.25]))  # 1 px wide
    assert gz.plausible_eye(np.array([[0.0, 0.0], [1.01, 0.5]]), np.array([0.5, 0.25]))
    assert not gz.plausible_eye(np.array([[0.0, 0.0], [10.0, 10.0]]), np.array([5.0, 5.0]))  # as tall as wide
    assert gz.plausible_eye(np.array([[0.0, 0.0], [10.0, 9.9]]), np.array([5.0, 5.0]))
    broken = LIDS.copy()
    broken[2, 1] = math.nan
    assert not gz.plausible_eye(broken, np.array([120.0, 49.0]))


@pytest.mark.parametrize("yaw,far", [(0.0, 1.0), (10.0, 1.0), (15.0, 0.75), (20.0, 0.5), (29.0, 0.05),
                                     (29.9, 0.02), (45.0, 0.02)])
def test_the_far_eye_fades_from_10_to_30_degrees(yaw, far):
    for sign in (1.0, -1.0):
        pose = turned(-sign * yaw, t=(0.0, 0.0, 0.6))
        assert gz.camera_yaw_deg(pose) == pytest.approx(sign * yaw, abs=1e-9)
        # camera to the person's left: the left eye is the near one
        want = (1.0, far) if sign > 0 else (far, 1.0)
        assert gz.eye_weights(pose) == pytest.approx(want, abs=1e-9)


def test_camera_yaw_is_measured_from_where_the_camera_is():
    # facing straight ahead but off to the side of the camera: the camera is seen at an angle
    pose = turned(0.0, t=(0.6, 0.0, 0.6))
    assert gz.camera_yaw_deg(pose) == pytest.approx(-45.0)


def test_combined_ray_of_opposite_eyes_is_none_and_its_origin_is_the_midpoint():
    pose = turned(0.0, t=(0.01, 0.02, 0.7))
    up, down = gz.Ray(np.zeros(3), np.array([0.0, 1.0, 0.0])), gz.Ray(np.zeros(3), np.array([0.0, -1.0, 0.0]))
    assert gz.combined_ray(gz.EyeRays(up, down), pose, (True, True)) is None
    nearly = gz.Ray(np.zeros(3), np.array([0.0, -1.0, 1e-8]) / math.hypot(1.0, 1e-8))
    tiny = gz.combined_ray(gz.EyeRays(up, nearly), pose, (True, True))
    assert tiny is not None and tiny.direction == pytest.approx([0.0, 0.0, 1.0])
    both = gz.combined_ray(gz.EyeRays(up, up), pose, (True, True))
    assert both.origin.tolist() == [0.01, 0.02, 0.7] and both.direction.tolist() == [0.0, 1.0, 0.0]
    assert gz.combined_ray(gz.EyeRays(None, up), pose, (True, True)).direction.tolist() == [0.0, 1.0, 0.0]
    assert gz.combined_ray(gz.EyeRays(up, None), pose, (True, True)).direction.tolist() == [0.0, 1.0, 0.0]


def test_screen_hit_at_its_edges():
    assert gz.screen_hit(gz.Ray(np.array([0.1, 0.2, 0.5]), np.array([0.0, 0.0, -1.0]))) == (0.1, 0.2)
    slant = gz.screen_hit(gz.Ray(np.array([0.0, 0.0, 0.5]), np.array([0.6, 0.0, -0.8])))
    assert slant == pytest.approx((0.375, 0.0))
    # a direction 1e-6 towards the screen still counts; flatter does not
    assert gz.screen_hit(gz.Ray(np.array([0.0, 0.0, 1e-6]), np.array([1.0, 0.0, -1e-6]))) == pytest.approx((1.0, 0.0))
    assert gz.screen_hit(gz.Ray(np.array([0.0, 0.0, 1e-6]), np.array([1.0, 0.0, -0.9e-6]))) is None
    # from on the screen or behind it: no hit in front
    assert gz.screen_hit(gz.Ray(np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.0, -1.0]))) is None
    assert gz.screen_hit(gz.Ray(np.array([0.1, 0.0, -0.2]), np.array([0.0, 0.0, -1.0]))) is None
    hit = gz.screen_hit(gz.Ray(np.array([0.1, 0.2, 0.5]), np.array([0.0, 0.0, -1.0])))
    assert all(type(v) is float for v in hit)


def test_on_screen_is_inclusive_and_takes_a_margin():
    assert gz.on_screen((0.3, 0.2), 0.6, 0.4) and gz.on_screen((-0.3, -0.2), 0.6, 0.4)
    assert not gz.on_screen((0.3001, 0.0), 0.6, 0.4) and not gz.on_screen((0.0, -0.2001), 0.6, 0.4)
    assert gz.on_screen((0.35, -0.25), 0.6, 0.4, margin=0.05)
    assert not gz.on_screen((0.3501, 0.0), 0.6, 0.4, margin=0.05)
    assert not gz.on_screen((0.0, 0.2501), 0.6, 0.4, margin=0.05)


def test_ray_through_two_points_and_its_refusal():
    r = gz.ray_through(np.array([1.0, 1.0, 1.0]), np.array([1.0, 4.0, 5.0]))
    assert r.origin.tolist() == [1.0, 1.0, 1.0] and r.direction == pytest.approx([0.0, 0.6, 0.8])
    assert gz.ray_through(np.zeros(3), np.array([1e-11, 0.0, 0.0])).direction == pytest.approx([1.0, 0.0, 0.0])
    for gap in (0.0, 1e-13):
        with pytest.raises(ValueError) as err:
            gz.ray_through(np.zeros(3), np.array([gap, 0.0, 0.0]))
        assert str(err.value) == "a ray needs two distinct points"


@pytest.mark.parametrize("gap", [1e-12, 1.5e-12])
def test_points_a_picometre_apart_or_more_still_make_a_ray(gap):
    # the resolution of "distinct": from 1e-12 m on two points are two, below it one
    r = gz.ray_through(np.zeros(3), np.array([0.0, 0.0, gap]))
    assert r.direction == pytest.approx([0.0, 0.0, 1.0])


def test_angle_between_directions_of_any_length():
    assert gz.angle_between_deg(np.array([2.0, 0.0, 0.0]), np.array([0.0, 0.0, 5.0])) == pytest.approx(90.0)
    assert gz.angle_between_deg(np.array([1.0, 0.0, 0.0]), np.array([-3.0, 0.0, 0.0])) == pytest.approx(180.0)
    assert gz.angle_between_deg(np.array([1.0, 1.0, 0.0]), np.array([4.0, 0.0, 0.0])) == pytest.approx(45.0)
    small = np.array([math.cos(1e-5), math.sin(1e-5), 0.0])
    assert gz.angle_between_deg(np.array([3.0, 0.0, 0.0]), small) == pytest.approx(math.degrees(1e-5), rel=1e-6)



def following_lids(pose: CameraPose, model: gz.EyeModel, eye: int, look: np.ndarray, share: tuple[float, float]):
    """An eye (at the head pose's centre) looking along `look` (camera frame), whose lid centroid
    has followed its iris by `share` (head x, y) from its resting place: (iris pixel, ring)."""
    mirror = np.array([1.0, 1.0, 1.0]) if eye == 0 else np.array([-1.0, 1.0, 1.0])
    centre = pose.to_camera(model.centres_array()[eye])
    iris = centre + model.iris_depth * look / np.linalg.norm(look)
    rest = centre - pose.rotation @ (np.asarray(model.aperture_offset) * mirror)
    moved = rest + pose.rotation @ (np.array([share[0], share[1], 0.0]) * (pose.rotation.T @ (iris - centre)))
    ring = project(moved) + np.array([[6.0, 1.0], [-6.0, -1.0], [2.0, 3.0], [-2.0, -3.0]])
    return project(iris), ring


@pytest.mark.parametrize("head_yaw", [0.0, 25.0])
@pytest.mark.parametrize("eye", [0, 1])
def test_a_lid_contour_that_follows_the_iris_is_undone(eye, head_yaw):
    """The lid centroid that follows the iris drags the anchored centre after it, which shrinks the
    eye's measured turn; with `aperture_follow` the centre stays put and the gaze is the eye's
    (exactly facing the camera; turned, to within the anchor's back-projection at the aperture's
    camera depth, which puts the followed centroid ~0.6 mm off along the ray)."""
    pose = turned(head_yaw)
    share = (0.35, 0.2)
    plain = {"anchor_weight": 1.0, "anchor_weight_vertical": 1.0, "aperture_parallax": (0.0, 0.0)}
    model = gz.EyeModel(**plain, aperture_follow=share)
    naive = gz.EyeModel(**plain, aperture_follow=(0.0, 0.0))
    centre = pose.to_camera(model.centres_array())[eye]
    forward = pose.rotation[:, 2]  # the eye at rest looks along the head's z
    look = pose.rotation @ np.array([math.sin(math.radians(25.0)), -0.15, math.cos(math.radians(25.0))])
    look /= np.linalg.norm(look)
    iris_px, ring = following_lids(pose, model, eye, look, share)
    args = {"aperture_left_px": ring} if eye == 0 else {"aperture_right_px": ring}
    irises = (iris_px, None) if eye == 0 else (None, iris_px)
    got = gz.eye_rays(pose, CAM, *irises, model, **args)
    ray = got.left if eye == 0 else got.right
    before = gz.eye_rays(pose, CAM, *irises, naive, **args)
    ray0 = before.left if eye == 0 else before.right
    # unfollowed, the centre slides after the iris (~1.5 mm) and the eye seems to turn less
    assert np.linalg.norm(ray0.origin - centre) > 1e-3
    assert gz.angle_between_deg(ray0.direction, forward) < gz.angle_between_deg(look, forward) - 5.0
    if head_yaw == 0.0:
        np.testing.assert_allclose(ray.origin, centre, atol=1e-6)
        assert gz.angle_between_deg(ray.direction, look) < 0.02
    else:
        assert np.linalg.norm(ray.origin - centre) < 0.5 * np.linalg.norm(ray0.origin - centre)
        assert gz.angle_between_deg(ray.direction, look) < 0.3 * gz.angle_between_deg(ray0.direction, look)
    # an eye whose iris is not given keeps the unfollowed anchor
    rings = (ring, None) if eye == 0 else (None, ring)
    alone = gz.eyeball_centres(pose, CAM, model, *rings)[eye]
    np.testing.assert_allclose(alone, gz.eyeball_centres(pose, CAM, naive, *rings)[eye])
    # the shares are bounded: 0 (a fixed point) .. 0.8
    with pytest.raises(ValueError, match="aperture_follow must be within 0 .. 0.8"):
        gz.EyeModel(aperture_follow=(0.81, 0.0))
    with pytest.raises(ValueError, match="aperture_follow must be within 0 .. 0.8"):
        gz.EyeModel(aperture_follow=(0.0, -0.01))


@pytest.mark.parametrize("eye", [0, 1])
def test_the_parallax_moves_the_anchor_by_the_cameras_slopes_over_the_eye(eye):
    """Seen from the side and from above or below, the anchored centre moves along the head's x
    and y by each parallax depth times the camera's slope over that eye (across and up-down over
    forward, in the head frame), the same way for both eyes."""
    pose = turned(-25.0, pitch_deg=-20.0)  # the camera well off the head's forward both ways
    base = gz.EyeModel(anchor_weight=1.0, anchor_weight_vertical=1.0, aperture_follow=(0.0, 0.0),
                       aperture_parallax=(0.0, 0.0))
    tilted = dataclasses.replace(base, aperture_parallax=(0.003, 0.006))
    ring, moved = aperture_case(pose, base, eye, np.array([0.001, 0.0, 0.0]))
    args = (ring, None) if eye == 0 else (None, ring)
    plain = gz.eyeball_centres(pose, CAM, base, *args)[eye]
    np.testing.assert_allclose(plain, moved, atol=1e-12)
    to_camera = pose.rotation.T @ -plain
    slopes = to_camera[:2] / to_camera[2]
    assert np.all(np.abs(slopes) > 0.2)
    got = gz.eyeball_centres(pose, CAM, tilted, *args)[eye]
    np.testing.assert_allclose(pose.rotation.T @ (got - plain), [0.003 * slopes[0], 0.006 * slopes[1], 0.0],
                               atol=1e-12)
    for bad in ((0.0201, 0.0), (0.0, -0.0201)):
        with pytest.raises(ValueError, match="aperture_parallax: at most 20 mm in each axis"):
            gz.EyeModel(aperture_parallax=bad)
