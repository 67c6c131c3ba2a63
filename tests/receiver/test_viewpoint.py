import numpy as np
import pytest

from gazelink.protocol.layout import load_layout
from gazelink.receiver.stereo import screen_disparity_m, views_for
from gazelink.receiver.viewpoint import Screen, off_axis_projection, project

SITE = load_layout().site("a")
CENTRE, ROT = SITE.display_pose()
SCREEN = Screen(SITE.display.width, SITE.display.height, CENTRE, ROT)
W, H = 1280, 720


def on_screen(x, y):
    return CENTRE + ROT @ np.array([x, y, 0.0])


@pytest.mark.parametrize("point", [(0.0, 0.0), (0.2, 0.1), (-0.29, -0.16), (0.1, -0.05)])
def test_a_point_on_the_screen_plane_lands_on_the_same_pixel_from_anywhere(point):
    expected = np.array([(point[0] / SCREEN.width + 0.5) * W, (0.5 - point[1] / SCREEN.height) * H])
    for eye in ([0, 0, 0.65], [0.2, 0.1, 0.5], [-0.3, -0.05, 1.2], [0.05, 0.2, 0.3]):
        proj, view = off_axis_projection(SCREEN, np.array(eye))
        assert np.allclose(project(proj, view, on_screen(*point), W, H), expected, atol=1e-6)


def test_points_behind_the_screen_show_parallax():
    far = CENTRE + ROT @ np.array([0.0, 0.0, -1.0])
    px = [project(*off_axis_projection(SCREEN, np.array([x, 0, 0.65])), far, W, H)[0] for x in (-0.1, 0.1)]
    assert px[1] > px[0]  # move right: through a window, a far point moves with you


def test_eye_behind_the_screen_is_refused():
    with pytest.raises(ValueError, match="not in front"):
        off_axis_projection(SCREEN, np.array([0, 0, -0.1]))


@pytest.mark.parametrize("depth", [0.4, 0.65, 1.0, 3.0])
def test_stereo_disparity_matches_the_formula(depth):
    ipd = 0.063
    eye = np.array([0.0, 0.0, 0.65])
    views = views_for("anaglyph", SCREEN, eye, W, H, ipd=ipd)
    point = CENTRE + ROT @ (eye - np.array([0.0, 0.0, depth]))  # straight ahead at distance `depth`
    xl, xr = (project(v.proj, v.view, point, W, H)[0] for v in views)
    measured_m = (xr - xl) / W * SCREEN.width
    assert measured_m == pytest.approx(screen_disparity_m(ipd, 0.65, depth), abs=1e-9)


def test_stereo_layouts():
    eye = np.array([0.0, 0.0, 0.65])
    assert [v.viewport for v in views_for("sbs", SCREEN, eye, W, H)] == [(0, 0, 640, 720), (640, 0, 640, 720)]
    assert [v.viewport for v in views_for("tb", SCREEN, eye, W, H)] == [(0, 360, 1280, 360), (0, 0, 1280, 360)]
    masks = [v.color_mask for v in views_for("anaglyph", SCREEN, eye, W, H)]
    assert masks == [(True, False, False), (False, True, True)]
    seq = [views_for("frame-sequential", SCREEN, eye, W, H, frame_index=i)[0].eye for i in range(4)]
    assert seq == ["left", "right", "left", "right"]
    left, right = views_for("sbs", SCREEN, eye, W, H, ipd=0.06)
    assert np.linalg.norm(left.eye_room - right.eye_room) == pytest.approx(0.06)
    with pytest.raises(ValueError, match="unknown stereo mode"):
        views_for("hologram", SCREEN, eye, W, H)


def test_life_size_when_the_avatar_eyes_are_in_the_screen_plane():
    """The paper's set-up: the remote face life-size, its eyes in the screen plane. With the
    seats as far apart as the display is from the viewer, the pupils' separation drawn on the
    physical screen equals the real interpupillary distance."""
    from gazelink.models.gltf import load_default_avatar
    from gazelink.protocol.layout import default_layout_text, parse_layout
    from gazelink.receiver import scene

    text = default_layout_text().replace("eyes = [0.0, 1.20, -0.35]", "eyes = [0.0, 1.20, -0.30]")
    layout = parse_layout(text, "life-size")
    site = layout.site("a")
    centre, rot = site.display_pose()
    screen = Screen(site.display.width, site.display.height, centre, rot)
    model = load_default_avatar()
    state = scene.seat_state(layout, "b")
    eyes = scene.eye_centres_room(state, model)
    depth = (np.asarray(site.seat.eyes) - eyes[0])[2]
    assert depth == pytest.approx(site.display.distance)  # the avatar's eyes lie in the screen plane
    proj, view = off_axis_projection(screen, site.default_viewer_eye())
    px = [project(proj, view, e, W, H) for e in eyes]
    on_screen_m = abs(px[0][0] - px[1][0]) / W * screen.width
    assert on_screen_m == pytest.approx(np.linalg.norm(eyes[0] - eyes[1]), rel=1e-6)
