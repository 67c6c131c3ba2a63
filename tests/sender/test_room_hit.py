"""The room ray caster against the room the receiver draws, and the sender's on-screen position of a
remote participant against the receiver's off-axis projection."""

from __future__ import annotations

import numpy as np
import pytest

from gazelink.models.room import build_room
from gazelink.protocol.layout import load_layout, parse_layout
from gazelink.receiver.viewpoint import Screen, off_axis_projection, project
from gazelink.sender.gaze import Ray
from gazelink.sender.room_hit import cast, on_screen_point, room_scene, seat_poses, to_display


def ray_mesh_t(origin: np.ndarray, direction: np.ndarray, positions: np.ndarray, tris: np.ndarray) -> float:
    """Nearest positive hit of a ray on a triangle soup (Möller–Trumbore), brute force."""
    v0, v1, v2 = (positions[tris[:, k]].astype(np.float64) for k in range(3))
    e1, e2 = v1 - v0, v2 - v0
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-12
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - v0
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    good = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
    return float(t[good].min()) if good.any() else np.inf


def test_cast_agrees_with_the_room_mesh_the_receiver_draws():
    """Random gaze rays from a seated viewer: the first hit on the receiver's room mesh (walls,
    floor, ceiling, table, rails) is where the caster says. Walls are 5 cm slabs in the mesh, so
    the inside faces are what a ray from the room meets."""
    layout = load_layout()
    r = layout.room
    mesh = build_room(r.width, r.depth, r.height, r.table_height)
    scene = room_scene(layout, {})  # no participants: the room alone
    origin = np.asarray(layout.site("a").seat.eyes)
    rng = np.random.default_rng(3)
    for _ in range(300):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        want = ray_mesh_t(origin, d, mesh.positions, mesh.indices)
        hit = cast(scene, Ray(origin, d))
        assert hit.t == pytest.approx(want, abs=1e-6), (d, hit.name)


def test_straight_ahead_through_the_screen_is_the_remote_face():
    layout = load_layout()
    a, b = layout.site("a"), layout.site("b")
    scene = room_scene(layout, seat_poses(layout, "a"))
    eye = np.asarray(a.seat.eyes)
    to_b = np.asarray(b.seat.eyes) - eye
    hit = cast(scene, Ray(eye, to_b / np.linalg.norm(to_b)))
    assert hit.name == "head" and hit.site == "b"
    # the face's front is a few cm in front of the eyes' plane of the avatar, which faces a
    assert 0.55 < hit.t < np.linalg.norm(to_b)


def test_down_up_and_sideways():
    layout = load_layout()
    scene = room_scene(layout, seat_poses(layout, "a"))
    eye = np.asarray(layout.site("a").seat.eyes)
    table = cast(scene, Ray(eye, np.array([0.0, -1.0, -0.6]) / np.linalg.norm([0, -1, -0.6])))
    assert table.name == "table" and table.point[1] == pytest.approx(layout.room.table_height)
    ceiling = cast(scene, Ray(eye, np.array([0.0, 1.0, 0.0])))
    assert ceiling.name == "ceiling" and ceiling.point[1] == pytest.approx(layout.room.height)
    wall = cast(scene, Ray(eye, np.array([1.0, 0.0, 0.0])))
    assert wall.name == "wall" and wall.point[0] == pytest.approx(layout.room.width / 2)


THREE_SITES = """
[room]
width = 4.0
depth = 5.0
height = 2.7
table_height = 0.74
[[seat]]
name = "south"
eyes = [0.0, 1.20, 0.35]
yaw_deg = 180.0
[[seat]]
name = "north"
eyes = [0.0, 1.20, -0.35]
yaw_deg = 0.0
[[seat]]
name = "east"
eyes = [0.3, 1.20, 0.0]
yaw_deg = 270.0
[[site]]
id = "a"
seat = "south"
display = { width = 0.60, height = 0.34, distance = 0.65, drop = 0.03 }
[[site]]
id = "b"
seat = "north"
display = { width = 0.60, height = 0.34, distance = 0.65, drop = 0.03 }
[[site]]
id = "c"
seat = "east"
display = { width = 0.60, height = 0.34, distance = 0.65, drop = 0.03 }
"""


def test_what_is_in_front_of_the_screen_is_not_looked_at():
    """The room begins at the screen plane: a participant seated between the viewer and their
    screen is not in the window, so a gaze through them hits what is behind the screen."""
    layout = parse_layout(THREE_SITES)
    a = layout.site("a")
    scene = room_scene(layout, seat_poses(layout, "a"))
    eye = np.asarray(a.seat.eyes)
    c = np.asarray(layout.site("c").seat.eyes)
    d = (c - eye) / np.linalg.norm(c - eye)
    assert cast(scene, Ray(eye, d)).site == "c"
    t_screen = a.display.distance / float(-d[2])  # where the ray crosses the screen plane
    beyond = cast(scene, Ray(eye, d), t_min=t_screen)
    assert beyond.site != "c" and beyond.t > t_screen


@pytest.mark.parametrize("viewer", [(0.0, 0.03, 0.65), (0.12, -0.02, 0.55), (-0.2, 0.08, 0.9)])
def test_on_screen_point_is_where_the_receiver_draws_it(viewer):
    """The sender's idea of where a remote participant's eyes are on its screen is the receiver's
    off-axis projection of them, for any viewer position."""
    layout = load_layout()
    a = layout.site("a")
    centre, rot = a.display_pose()
    screen = Screen(a.display.width, a.display.height, centre, rot)
    w, h = 1200, 680  # pixels of the 60 × 34 cm display
    proj, view = off_axis_projection(screen, np.asarray(viewer))
    b_eyes = np.asarray(layout.site("b").seat.eyes)
    px = project(proj, view, b_eyes, w, h)
    drawn = ((px[0] / w - 0.5) * a.display.width, (0.5 - px[1] / h) * a.display.height)
    got = on_screen_point(np.asarray(viewer), to_display(a, b_eyes))
    assert got is not None and np.allclose(got, drawn, atol=1e-9)
    assert on_screen_point(np.asarray(viewer), np.array([0.0, 0.0, 0.1])) is None  # in front of the screen
