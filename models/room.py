"""The conference room mesh, built from the session layout's room size."""

from __future__ import annotations

from gazelink.models.geometry import Color, Mesh, box, merge

WALL = (0.62, 0.66, 0.70)
WALL_ACCENT = (0.45, 0.52, 0.58)
FLOOR = (0.42, 0.33, 0.25)
CEILING = (0.85, 0.85, 0.83)
TABLE = (0.55, 0.42, 0.30)
FRAME = (0.24, 0.17, 0.12)
SKY = (0.55, 0.66, 0.76)
FIELD = (0.48, 0.56, 0.32)
BOARD = (0.90, 0.91, 0.90)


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
        # what hangs on a wall is, to a gaze ray, the wall (a few centimetres nearer)
    ] + [("wall", centre, size) for _, centre, size in wall_hangings(width, depth)]


def wall_hangings(width: float, depth: float) -> list[tuple[Color, Vec3, Vec3]]:
    """(colour, centre, size) boxes on both end walls: two framed landscapes either side of the
    middle and a whiteboard near the corner — something for the eye behind a remote participant."""
    out: list[tuple[Color, Vec3, Vec3]] = []
    for wall_z in (-depth / 2, depth / 2):
        inward = 1.0 if wall_z < 0 else -1.0
        for x in (-0.95, 0.95):
            out += [(FRAME, (x, 1.22, wall_z + inward * 0.015), (0.60, 0.46, 0.03)),
                    (SKY, (x, 1.29, wall_z + inward * 0.032), (0.52, 0.22, 0.005)),
                    (FIELD, (x, 1.11, wall_z + inward * 0.032), (0.52, 0.16, 0.005))]
        out.append((BOARD, (width / 2 - 0.35, 1.25, wall_z + inward * 0.012), (0.6, 0.5, 0.02)))
    return out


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
    ] + [box(centre, size, colours[name]) for name, centre, size in furniture(width, depth, table_height)
         if name in colours] + [box(centre, size, colour) for colour, centre, size in wall_hangings(width, depth)]
    return merge(parts)
