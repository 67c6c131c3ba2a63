"""The conference room mesh, built from the session layout's room size."""

from __future__ import annotations

from gazelink.models.geometry import Mesh, box, merge

WALL = (0.62, 0.66, 0.70)
WALL_ACCENT = (0.45, 0.52, 0.58)
FLOOR = (0.42, 0.33, 0.25)
CEILING = (0.85, 0.85, 0.83)
TABLE = (0.55, 0.42, 0.30)


TABLE_SIZE = (1.4, 0.45)

Vec3 = tuple[float, float, float]


def furniture(width: float, depth: float, table_height: float) -> list[tuple[str, Vec3, Vec3]]:
    """The solid things inside the room: (name, centre, size) boxes. The sender's ray caster
    uses the same list, so what the gaze hits is what the receiver draws."""
    hd = depth / 2
    return [
        ("table", (0.0, table_height - 0.02, 0.0), (TABLE_SIZE[0], 0.04, TABLE_SIZE[1])),
        ("table", (0.0, (table_height - 0.04) / 2, 0.0), (0.08, table_height - 0.04, 0.08)),
        # a picture rail on the far walls gives the eye a depth cue
        ("rail", (0.0, 1.6, -hd + 0.01), (width, 0.06, 0.02)),
        ("rail", (0.0, 1.6, hd - 0.01), (width, 0.06, 0.02)),
    ]


def build_room(width: float, depth: float, height: float, table_height: float) -> Mesh:
    t = 0.05
    hw, hd = width / 2, depth / 2
    colours = {"table": TABLE, "rail": WALL_ACCENT}
    parts = [
        box((0.0, -t / 2, 0.0), (width, t, depth), FLOOR),
        box((0.0, height + t / 2, 0.0), (width, t, depth), CEILING),
        box((0.0, height / 2, -hd - t / 2), (width, height, t), WALL),
        box((0.0, height / 2, hd + t / 2), (width, height, t), WALL),
        box((-hw - t / 2, height / 2, 0.0), (t, height, depth), WALL_ACCENT),
        box((hw + t / 2, height / 2, 0.0), (t, height, depth), WALL_ACCENT),
    ] + [box(centre, size, colours[name]) for name, centre, size in furniture(width, depth, table_height)]
    return merge(parts)
