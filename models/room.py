"""The conference room mesh, built from the session layout's room size."""

from __future__ import annotations

from models.geometry import Mesh, box, merge

WALL = (0.62, 0.66, 0.70)
WALL_ACCENT = (0.45, 0.52, 0.58)
FLOOR = (0.42, 0.33, 0.25)
CEILING = (0.85, 0.85, 0.83)
TABLE = (0.55, 0.42, 0.30)


def build_room(width: float, depth: float, height: float, table_height: float,
               table_size: tuple[float, float] = (1.4, 0.45)) -> Mesh:
    t = 0.05
    hw, hd = width / 2, depth / 2
    parts = [
        box((0.0, -t / 2, 0.0), (width, t, depth), FLOOR),
        box((0.0, height + t / 2, 0.0), (width, t, depth), CEILING),
        box((0.0, height / 2, -hd - t / 2), (width, height, t), WALL),
        box((0.0, height / 2, hd + t / 2), (width, height, t), WALL),
        box((-hw - t / 2, height / 2, 0.0), (t, height, depth), WALL_ACCENT),
        box((hw + t / 2, height / 2, 0.0), (t, height, depth), WALL_ACCENT),
        # a picture rail on the far walls gives the eye a depth cue
        box((0.0, 1.6, -hd + 0.01), (width, 0.06, 0.02), WALL_ACCENT),
        box((0.0, 1.6, hd - 0.01), (width, 0.06, 0.02), WALL_ACCENT),
        box((0.0, table_height - 0.02, 0.0), (table_size[0], 0.04, table_size[1]), TABLE),
        box((0.0, (table_height - 0.04) / 2, 0.0), (0.08, table_height - 0.04, 0.08), TABLE),
    ]
    return merge(parts)
