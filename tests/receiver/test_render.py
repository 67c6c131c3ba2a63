"""Headless rendering on EGL (llvmpipe): pixels, with tolerances."""

from dataclasses import replace

import numpy as np
import pytest

from gazelink.models.avatar import build_default_avatar
from gazelink.protocol.layout import load_layout
from gazelink.protocol.messages import GazeState, TrackingState
from gazelink.receiver import animation, scene
from gazelink.receiver.render import auto_samples
from gazelink.receiver.viewpoint import Screen, off_axis_projection, project

LAYOUT = load_layout()
MODEL = build_default_avatar()
W, H = 640, 360


@pytest.fixture(scope="module")
def renderer(make_renderer):
    return make_renderer(W, H)


def view_of_a():
    site = LAYOUT.site("a")
    centre, rot = site.display_pose()
    eye = site.default_viewer_eye()
    proj, view = off_axis_projection(Screen(site.display.width, site.display.height, centre, rot), eye)
    return proj, view, centre + rot @ eye


def render_b_looking_at(renderer, goal, lid=1.0):
    proj, view, eye_room = view_of_a()
    state = scene.seat_state(LAYOUT, "b")
    state = animation.on_gaze(state, GazeState(tuple(goal), lid, lid, 1.0, TrackingState.FIXATION, "", 0), 0)
    for t in range(0, 400_000_000, 20_000_000):
        state = animation.advance(state, t, np.asarray(goal))
    renderer.render(scene.room_items() + scene.avatar_items(state, MODEL, 400_000_000), proj, view, eye_room)
    return renderer.read(), state


def pupil_centroids(img, state):
    """Centroid (pixels) of the darkest pixels around each projected eye centre."""
    proj, view, _ = view_of_a()
    out = []
    for c in scene.eye_centres_room(state, MODEL):
        px, py = project(proj, view, c, W, H).round().astype(int)
        patch = img[py - 12:py + 13, px - 14:px + 15].astype(float).sum(axis=2)
        ys, xs = np.nonzero(patch < 30)  # the pupil is near black; lashes are not
        assert len(xs) >= 3, "no pupil pixels found"
        out.append((px - 14 + xs.mean(), py - 12 + ys.mean()))
    return np.array(out)


def test_frame_shows_the_avatar_in_front_of_the_room(renderer):
    img, state = render_b_looking_at(renderer, LAYOUT.site("a").seat.eyes)
    assert img.shape == (H, W, 3)
    proj, view, _ = view_of_a()
    head_px = project(proj, view, state.head_position + np.array([0, -0.03, 0.0]), W, H).astype(int)
    skin = img[head_px[1], head_px[0]].astype(int)
    assert skin[0] > skin[2] + 40  # skin is reddish, the walls are bluish grey
    wall = img[20, 20].astype(int)
    assert abs(wall[0] - wall[2]) < 40


def test_pupils_move_with_the_fixation(renderer):
    eyes_a = np.asarray(LAYOUT.site("a").seat.eyes)
    centre_img, centre_state = render_b_looking_at(renderer, eyes_a)
    # b faces +z; its left (+x in the room) is the viewer's right in a's image
    left_img, left_state = render_b_looking_at(renderer, eyes_a + np.array([0.35, 0.0, 0.0]))
    right_img, right_state = render_b_looking_at(renderer, eyes_a + np.array([-0.35, 0.0, 0.0]))
    c = pupil_centroids(centre_img, centre_state)
    lft = pupil_centroids(left_img, left_state)
    rgt = pupil_centroids(right_img, right_state)
    assert np.all(lft[:, 0] - c[:, 0] > 1.5) and np.all(c[:, 0] - rgt[:, 0] > 1.5)
    assert np.all(np.abs(lft[:, 1] - c[:, 1]) < 1.5)  # a horizontal move stays horizontal


def test_closed_lids_hide_the_pupils(renderer):
    eyes_a = LAYOUT.site("a").seat.eyes
    img, state = render_b_looking_at(renderer, eyes_a, lid=0.0)
    with pytest.raises(AssertionError, match="no pupil"):
        pupil_centroids(img, state)


def test_cached_room_gives_the_same_frame_and_follows_the_viewpoint(make_renderer):
    from gazelink.receiver.stereo import views_for

    cached, plain = make_renderer(W, H), make_renderer(W, H)
    site = LAYOUT.site("a")
    centre, rot = site.display_pose()
    screen = Screen(site.display.width, site.display.height, centre, rot)
    state = scene.seat_state(LAYOUT, "b")
    items = scene.room_items() + scene.avatar_items(state, MODEL, 0)
    for eye in (site.default_viewer_eye(), site.default_viewer_eye(), site.default_viewer_eye() + [0.1, 0.0, 0.0]):
        views = views_for("mono", screen, eye, W, H)
        cached.render_views(items, views)
        v = views[0]
        plain.render(items, v.proj, v.view, v.eye_room)
        assert np.abs(cached.read().astype(int) - plain.read().astype(int)).max() <= 1


def drawn_plainly(renderer, items, views):
    """The frame drawn with no cache: every view whole (room and avatars) into its viewport and
    colour channels, as the renderer did before it kept backgrounds."""
    for v in views:
        renderer.render(items, v.proj, v.view, v.eye_room, v.viewport, v.color_mask)
    return renderer.read()


@pytest.mark.parametrize("mode", ["mono", "sbs", "anaglyph", "frame-sequential"])
def test_a_frame_prepared_ahead_is_the_same_frame(make_renderer, mode):
    from gazelink.receiver.stereo import views_for

    ahead, plain = make_renderer(W, H), make_renderer(W, H)
    site = LAYOUT.site("a")
    centre, rot = site.display_pose()
    screen = Screen(site.display.width, site.display.height, centre, rot)
    eyes_a = np.asarray(site.seat.eyes)
    ahead.prepare()  # nothing to prepare yet: a no-op
    frames = []
    # frame-sequential alternates the eyes, so its two backgrounds are each used every other frame
    viewpoints = [site.default_viewer_eye()] * 5 + [site.default_viewer_eye() + [0.1, 0.0, 0.0]] * 3
    for k, eye in enumerate(viewpoints):
        state = scene.seat_state(LAYOUT, "b")
        # the avatar sways and looks somewhere else each frame: stale pixels of the last frame
        # would show where it was (drawing over them would not hide them)
        state = replace(state, head_position=state.head_position + np.array([0.02 * (k % 2), 0.0, 0.0]),
                        fixation=eyes_a + np.array([0.15 * (k - 2), 0.05 * k, 0.0]))
        items = scene.room_items() + scene.avatar_items(state, MODEL, 0)
        views = views_for(mode, screen, eye, W, H, k)
        ahead.render_views(items, views)
        got, want = ahead.read(), drawn_plainly(plain, items, views)
        assert np.array_equal(got, want), (mode, k)
        frames.append(got)
        if k != 3:  # one frame that is not prepared ahead: render_views copies the room itself
            ahead.prepare()
            ahead.prepare()  # twice is once
    assert np.abs(frames[0].astype(int) - frames[2].astype(int)).max() > 40  # the avatar did move


def test_switching_modes_and_viewpoints_keeps_the_frames_right(make_renderer):
    """One renderer through modes and viewpoints in turn (its two kept rooms reused, replaced,
    freed) draws what drawing every view whole draws."""
    from gazelink.receiver.stereo import views_for

    cached, plain = make_renderer(W, H), make_renderer(W, H)
    site = LAYOUT.site("a")
    centre, rot = site.display_pose()
    screen = Screen(site.display.width, site.display.height, centre, rot)
    items = scene.room_items() + scene.avatar_items(scene.seat_state(LAYOUT, "b"), MODEL, 0)
    moved = site.default_viewer_eye() + [0.08, 0.02, 0.0]
    rest = site.default_viewer_eye()
    steps = [("mono", rest), ("anaglyph", rest), ("anaglyph", moved), ("mono", moved), ("sbs", rest),
             ("anaglyph", rest), ("frame-sequential", moved), ("frame-sequential", moved), ("mono", rest)]
    for k, (mode, eye) in enumerate(steps):
        views = views_for(mode, screen, eye, W, H, k)
        cached.render_views(items, views)
        assert np.array_equal(cached.read(), drawn_plainly(plain, items, views)), (k, mode)
        cached.prepare()


def test_anaglyph_keeps_each_eye_in_its_channels(make_renderer):
    """Red is the left eye's frame, green and blue the right eye's, room and avatar alike."""
    from gazelink.receiver.stereo import views_for

    r = make_renderer(W, H)
    site = LAYOUT.site("a")
    centre, rot = site.display_pose()
    screen = Screen(site.display.width, site.display.height, centre, rot)
    items = scene.room_items() + scene.avatar_items(scene.seat_state(LAYOUT, "b"), MODEL, 0)
    left, right = (replace(v, color_mask=(True, True, True), eye="mono")
                   for v in views_for("anaglyph", screen, site.default_viewer_eye(), W, H))
    r.render_views(items, [left])
    left_img = r.read()
    r.render_views(items, [right])
    right_img = r.read()
    for _ in range(2):  # the second frame from the cached room
        r.render_views(items, views_for("anaglyph", screen, site.default_viewer_eye(), W, H))
        img = r.read()
        assert np.array_equal(img[:, :, 0], left_img[:, :, 0])
        assert np.array_equal(img[:, :, 1:], right_img[:, :, 1:])
    assert np.abs(left_img.astype(int) - right_img.astype(int)).max() > 40  # the eyes do differ


def test_two_renderers_in_one_process_keep_their_own_frames(make_renderer):
    # each standalone context becomes current when made; a renderer must not draw into another's
    proj, view, eye_room = view_of_a()
    first = make_renderer(W, H)
    first.render(scene.room_items(), proj, view, eye_room)
    room_only = first.read()
    second = make_renderer(W, H)
    img, _ = render_b_looking_at(second, LAYOUT.site("a").seat.eyes)
    assert np.abs(img.astype(int) - room_only.astype(int)).max() > 40  # the avatar is in front
    assert np.array_equal(first.read(), room_only)
    first.render(scene.room_items(), proj, view, eye_room)
    assert np.array_equal(first.read(), room_only) and np.array_equal(second.read(), img)


@pytest.mark.parametrize("mode", ["mono", "anaglyph"])
def test_a_moving_viewpoint_draws_straight_into_the_frame(make_renderer, mode):
    """A tracked head moves the viewpoint every frame: each frame is what drawing every view
    whole draws, with no room copied in (a background for a viewpoint that does not come back is
    two full-frame copies wasted); once the viewpoint holds still, the kept room is used again."""
    from gazelink.receiver.stereo import views_for

    r, plain = make_renderer(W, H, 4), make_renderer(W, H, 4)
    site = LAYOUT.site("a")
    centre, rot = site.display_pose()
    screen = Screen(site.display.width, site.display.height, centre, rot)
    items = scene.room_items() + scene.avatar_items(scene.seat_state(LAYOUT, "b"), MODEL, 0)
    rest = site.default_viewer_eye()
    for k in range(6):
        views = views_for(mode, screen, rest + [0.004 * k, 0.001 * k, 0.0], W, H, k)
        r.render_views(items, views)
        assert np.array_equal(r.read(), drawn_plainly(plain, items, views)), k
        r.prepare()
    assert r.room_copies == 0
    views = views_for(mode, screen, rest, W, H)
    for k in range(4):
        r.render_views(items, views)
        assert np.array_equal(r.read(), drawn_plainly(plain, items, views)), k
        r.prepare()
    assert r.room_copies >= 2  # held still: the room is copied in ahead of each frame


@pytest.mark.parametrize(("gl", "most", "chosen"), [
    ("llvmpipe (LLVM 15.0.6, 256 bits)", 8, 0), ("softpipe", 4, 0), ("Google SwiftShader", 4, 0),
    ("NVIDIA GeForce RTX 3060/PCIe/SSE2", 32, 4), ("Mesa Intel(R) UHD Graphics 620 (KBL GT2)", 16, 4),
    ("Apple M2", 2, 2),
])
def test_auto_msaa_is_off_on_a_software_rasteriser_and_four_on_a_gpu(gl, most, chosen):
    assert auto_samples(gl, most) == chosen


def test_a_renderer_asked_for_auto_msaa_draws_with_what_its_gl_calls_for(make_renderer):
    r = make_renderer(64, 36, samples=None)
    assert r.samples == auto_samples(r.ctx.info["GL_RENDERER"], r.ctx.max_samples)
    assert r.read().shape == (36, 64, 3)
