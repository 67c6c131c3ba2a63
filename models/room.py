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


#: The shared table's top: width across the seats' line of sight (x), and its longest length
#: along it (z). The table runs down the room's middle, under every site's screen: through a
#: desk monitor's window (its bottom edge ~17° below the eyes, 65 cm away) a 0.74 m table top
#: is in view only from ~1.5 m out, so for each viewer to see the others at a table it reaches
#: well past the far seat. The part among the seats lies below every window and under the
#: avatars' chests: it is never seen, and the eyes stay ~46 cm above it.
TABLE_SIZE = (1.2, 3.8)
#: In a smaller room the table keeps this far from the walls (or takes 60% of the room).
TABLE_WALL_GAP = 0.5
TABLE_TOP = 0.04
LEG = 0.06

Vec3 = tuple[float, float, float]


def furniture(width: float, depth: float, table_height: float) -> list[tuple[str, Vec3, Vec3]]:
    """The solid things inside the room: (name, centre, size) boxes. The sender's ray caster
    uses the same list, so what the gaze hits is what the receiver draws."""
    hd = depth / 2
    return table(width, depth, table_height) + [
        # a picture rail on the far walls gives the eye a depth cue
        ("rail", (0.0, 1.6, -hd + 0.01), (width, 0.06, 0.02)),
        ("rail", (0.0, 1.6, hd - 0.01), (width, 0.06, 0.02)),
        # what hangs on a wall is, to a gaze ray, the wall (a few centimetres nearer)
    ] + [("wall", centre, size) for _, centre, size in wall_hangings(width, depth)]


def table(width: float, depth: float, table_height: float) -> list[tuple[str, Vec3, Vec3]]:
    """The shared table as boxes: its top and four legs, fitted inside the room."""
    top_w = min(TABLE_SIZE[0], max(0.6 * width, width - 2 * TABLE_WALL_GAP))
    top_l = min(TABLE_SIZE[1], max(0.6 * depth, depth - 2 * TABLE_WALL_GAP))
    leg_h = table_height - TABLE_TOP
    out: list[tuple[str, Vec3, Vec3]] = [
        ("table", (0.0, table_height - TABLE_TOP / 2, 0.0), (top_w, TABLE_TOP, top_l))]
    if leg_h <= 0.0:
        return out  # a table top on the floor has no legs
    # legs set in a little from the corners, as on a real table: the far ones show below its edge
    lx, lz = max(0.0, top_w / 2 - 0.08), max(0.0, top_l / 2 - 0.08)
    return out + [("table", (sx * lx, leg_h / 2, sz * lz), (LEG, leg_h, LEG)) for sx in (-1, 1) for sz in (-1, 1)]


def _landscape(centre: Vec3, along_x: bool, inward: float) -> list[tuple[Color, Vec3, Vec3]]:
    """A framed landscape on a wall: the frame, then sky over field a little proud of it.
    `centre` is on the wall's face, the wall runs along x (an end wall) or z (a side wall), and
    `inward` (+1/-1) points into the room along the wall's normal."""
    out: list[tuple[Color, Vec3, Vec3]] = []
    # (colour, rise above the centre, distance out from the wall, thickness, width, height)
    for colour, rise, out_of_wall, thick, w, h in ((FRAME, 0.0, 0.015, 0.03, 0.60, 0.46),
                                                    (SKY, 0.07, 0.032, 0.005, 0.52, 0.22),
                                                    (FIELD, -0.11, 0.032, 0.005, 0.52, 0.16)):
        y = centre[1] + rise
        if along_x:
            out.append((colour, (centre[0], y, centre[2] + inward * out_of_wall), (w, h, thick)))
        else:
            out.append((colour, (centre[0] + inward * out_of_wall, y, centre[2]), (thick, h, w)))
    return out


def wall_hangings(width: float, depth: float) -> list[tuple[Color, Vec3, Vec3]]:
    """(colour, centre, size) boxes on the walls: on both end walls two framed landscapes either
    side of the middle and a whiteboard near the corner — something for the eye behind a remote
    participant; on both side walls, in a room long enough, a landscape toward each end (what the
    seats of a round table, turned toward a side wall, see)."""
    out: list[tuple[Color, Vec3, Vec3]] = []
    for wall_z in (-depth / 2, depth / 2):
        inward = 1.0 if wall_z < 0 else -1.0
        for x in (-0.95, 0.95):
            out += _landscape((x, 1.22, wall_z), True, inward)
        out.append((BOARD, (width / 2 - 0.35, 1.25, wall_z + inward * 0.012), (0.6, 0.5, 0.02)))
    if depth >= 3.0:
        for wall_x in (-width / 2, width / 2):
            for z in (-1.1, 1.1):
                out += _landscape((wall_x, 1.22, z), False, 1.0 if wall_x < 0 else -1.0)
    return out


def build_room(width: float, depth: float, height: float, table_height: float, *, shared_table: bool = True) -> Mesh:
    """The room's mesh; without the shared table for a webcam's view of a participant's own
    desk side (the table that runs on past the others is only in the shared room)."""
    t = 0.05
    hw, hd = width / 2, depth / 2
    colours = {"table": TABLE, "rail": WALL_ACCENT} if shared_table else {"rail": WALL_ACCENT}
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
