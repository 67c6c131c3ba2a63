"""What the participant looks at in the shared room: a small, pure ray caster.

The screen is a window into the room rendered for this participant, so the fixation point is the
first thing in the room along the gaze ray continued behind the screen. The room is what
models/room.py builds from the session layout (same sizes): the inside of the walls, floor and
ceiling (an axis-aligned box the ray leaves), solid boxes for the table top, its leg and the
picture rails, and the remote participants as ellipsoids — head and torso — at their seats or
wherever their last head pose put them (the default avatar's proportions, head frame: x left,
y up, z forward, origin at the eye midpoint).

Also here: where a remote participant's eyes are drawn on this site's screen — the off-axis
view of a window: a room point P seen from the viewer's eye E lands where the segment E→P meets
the screen plane.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from gazelink.models.room import furniture
from gazelink.protocol.layout import Room, SessionLayout, Site
from gazelink.sender.gaze import Ray

#: The avatar as ellipsoids in its head frame: (centre, radii), metres (models/avatar.py's
#: cranium with face and hair, and its torso).
HEAD_ELLIPSOID = ((0.0, 0.0, -0.075), (0.080, 0.110, 0.100))
TORSO_ELLIPSOID = ((0.0, -0.34, -0.09), (0.21, 0.16, 0.11))
#: A gaze ray that leaves the room (it cannot, from inside) ends this far away.
FAR_M = 10.0


@dataclass(frozen=True)
class Box:
    lo: np.ndarray
    hi: np.ndarray
    name: str


@dataclass(frozen=True)
class Ellipsoid:
    centre: np.ndarray    # room
    rotation: np.ndarray  # its axes → room
    radii: np.ndarray
    name: str
    site: str = ""        # the participant it belongs to


@dataclass(frozen=True)
class RoomScene:
    interior: Box                 # the ray leaves it through a wall, the floor or the ceiling
    solids: tuple[Box, ...]
    bodies: tuple[Ellipsoid, ...]


@dataclass(frozen=True)
class Hit:
    point: np.ndarray
    t: float
    name: str     # "wall", "floor", "ceiling", "table", "rail", "head", "torso", "far"
    site: str = ""  # whose head or torso


def _box(centre: tuple[float, float, float], size: tuple[float, float, float], name: str) -> Box:
    c, s = np.asarray(centre, np.float64), np.asarray(size, np.float64) / 2
    return Box(c - s, c + s, name)


def room_solids(room: Room) -> tuple[Box, ...]:
    """The solid furniture inside the room: the very boxes models/room.py draws."""
    pieces = furniture(room.width, room.depth, room.table_height)
    return tuple(_box(centre, size, name) for name, centre, size in pieces)


def participant_bodies(site_id: str, position: np.ndarray, rotation: np.ndarray) -> tuple[Ellipsoid, Ellipsoid]:
    """Head and torso of the participant whose eye midpoint is `position` (room) and head
    rotation (head → room) is `rotation`."""
    out = []
    for (c, r), name in ((HEAD_ELLIPSOID, "head"), (TORSO_ELLIPSOID, "torso")):
        out.append(Ellipsoid(np.asarray(position, np.float64) + rotation @ np.asarray(c), np.asarray(rotation),
                             np.asarray(r, np.float64), name, site_id))
    return out[0], out[1]


def seat_poses(layout: SessionLayout, exclude: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every other site's participant at rest in their seat: site → (eye midpoint, head rotation)."""
    return {s.id: (np.asarray(s.seat.eyes, np.float64), s.seat.head_rotation)
            for s in layout.sites if s.id != exclude}


def room_scene(layout: SessionLayout, heads: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> RoomScene:
    """The room with the given participants (site → (eye midpoint, head rotation), room frame)."""
    r = layout.room
    interior = Box(np.array([-r.width / 2, 0.0, -r.depth / 2]), np.array([r.width / 2, r.height, r.depth / 2]),
                   "interior")
    solids = room_solids(r)
    bodies = tuple(e for site, (pos, rot) in heads.items() for e in participant_bodies(site, pos, rot))
    return RoomScene(interior, solids, bodies)


def _slab(ray: Ray, box: Box) -> tuple[float, float]:
    """Entry and exit parameters of the ray through an axis-aligned box (entry > exit: a miss).
    Plain floats: a handful of boxes per frame, where numpy's per-call cost would dominate."""
    near, far = -math.inf, math.inf
    for o, d, lo, hi in zip(ray.origin.tolist(), ray.direction.tolist(), box.lo.tolist(), box.hi.tolist(),
                              strict=True):
        if abs(d) < 1e-15:
            if o < lo or o > hi:
                return math.inf, -math.inf  # parallel to this slab and outside it
            continue
        t1, t2 = (lo - o) / d, (hi - o) / d
        if t1 > t2:
            t1, t2 = t2, t1
        near, far = max(near, t1), min(far, t2)
    return near, far


def _ellipsoid_t(ray: Ray, e: Ellipsoid) -> float | None:
    """First ray parameter on the ellipsoid's surface from outside (None: a miss or inside)."""
    o = (e.rotation.T @ (ray.origin - e.centre)) / e.radii
    d = (e.rotation.T @ ray.direction) / e.radii
    a = float(d @ d)
    b = float(o @ d)
    c = float(o @ o) - 1.0
    disc = b * b - a * c
    if disc < 0 or c < 0:
        return None
    t = (-b - math.sqrt(disc)) / a
    return t if t >= 0 else None


def _interior_exit(ray: Ray, box: Box) -> tuple[float, str]:
    """Where a ray from inside the room leaves it, and through what."""
    o, d = ray.origin, ray.direction
    best, name = math.inf, "far"
    for axis in range(3):
        if abs(d[axis]) < 1e-12:
            continue
        bound = box.hi[axis] if d[axis] > 0 else box.lo[axis]
        t = (bound - o[axis]) / d[axis]
        if 0 <= t < best:
            best = t
            name = "wall" if axis != 1 else ("ceiling" if d[axis] > 0 else "floor")
    return best, name


def cast(scene: RoomScene, ray: Ray, t_min: float = 0.0) -> Hit:
    """The first surface along `ray` (room frame, unit direction) at a parameter >= t_min."""
    start = ray.at(t_min)
    r = Ray(start, ray.direction)
    best, name, site = math.inf, "far", ""
    lo, hi = scene.interior.lo, scene.interior.hi
    if np.all(start >= lo - 1e-9) and np.all(start <= hi + 1e-9):
        best, name = _interior_exit(r, scene.interior)
    else:
        near, far = _slab(r, scene.interior)  # from outside the room: its far side is a wall too
        if near <= far and far >= 0:
            best, name = far, "wall"
    for box in scene.solids:
        near, far = _slab(r, box)
        if near <= far and far >= 0 and 0 <= near < best:
            best, name, site = near, box.name, ""
    for body in scene.bodies:
        t = _ellipsoid_t(r, body)
        if t is not None and t < best:
            best, name, site = t, body.name, body.site
    if not math.isfinite(best):
        best, name = FAR_M, "far"
    return Hit(r.at(best), t_min + best, name, site)


def to_display(site: Site, point_room: np.ndarray) -> np.ndarray:
    centre, rot = site.display_pose()
    return rot.T @ (np.asarray(point_room, np.float64) - centre)


def to_room(site: Site, point_display: np.ndarray) -> np.ndarray:
    centre, rot = site.display_pose()
    return centre + rot @ np.asarray(point_display, np.float64)


def on_screen_point(viewer_display: np.ndarray, point_display: np.ndarray) -> tuple[float, float] | None:
    """Where `point_display` (behind the screen, z < 0) is drawn on the screen plane for a viewer
    whose eye is at `viewer_display` (z > 0); None for a point not behind the screen."""
    e = np.asarray(viewer_display, np.float64)
    p = np.asarray(point_display, np.float64)
    if e[2] <= 1e-6 or p[2] >= 0:
        return None
    s = e + (p - e) * (e[2] / (e[2] - p[2]))
    return (float(s[0]), float(s[1]))
