"""The room as each site's window shows it: the shared table in view past the others, the
framed pictures on the wall behind them, the others' eyes never hidden by the room. Rays from
the seated eye through the window, cast by the sender's caster on the very boxes the receiver
draws (models/room.py) with the remote participants seated."""

from __future__ import annotations

import numpy as np
import pytest

from gazelink.models.room import FRAME, furniture, wall_hangings
from gazelink.protocol.layout import SessionLayout, Site, load_layout
from gazelink.sender.gaze import Ray
from gazelink.sender.room_hit import Hit, cast, on_screen_point, room_scene, seat_poses, to_display, to_room

LAYOUTS = {"default": load_layout(), "three-sites": load_layout("three-sites")}


def through_window(layout: SessionLayout, site: Site, u: float, v: float) -> Hit:
    """What the site's viewer sees at (u, v) of its window: -1..1 from left to right, bottom to top."""
    eye = np.asarray(site.seat.eyes, np.float64)
    d = site.display
    target = to_room(site, np.array([u * d.width / 2, v * d.height / 2, 0.0]))
    ray = (target - eye) / np.linalg.norm(target - eye)
    return cast(room_scene(layout, seat_poses(layout, site.id)), Ray(eye, ray))


@pytest.mark.parametrize("name", LAYOUTS)
def test_every_site_sees_the_table_past_the_others(name):
    """Along the window's bottom edge: the table top for a fair part of it — with two sites on
    both sides of the other's shoulders, with three between the other two."""
    layout = LAYOUTS[name]
    for site in layout.sites:
        hits = {u: through_window(layout, site, u, -0.97) for u in np.linspace(-0.95, 0.95, 39)}
        table = [u for u, h in hits.items() if h.name == "table"]
        assert len(table) >= 8, (site.id, hits)
        if len(layout.sites) == 2:
            assert min(table) < -0.5 and max(table) > 0.5, (site.id, table)
        else:
            assert any(abs(u) < 0.1 for u in table), (site.id, table)
        # what is seen of it is its top, beyond the screen plane
        assert all(to_display(site, hits[u].point)[2] < 0 for u in table)
        assert all(hits[u].point[1] == pytest.approx(layout.room.table_height) for u in table if abs(u) < 0.9)


@pytest.mark.parametrize("name", LAYOUTS)
def test_the_others_eyes_are_never_hidden_by_the_room(name):
    layout = LAYOUTS[name]
    for site in layout.sites:
        scene = room_scene(layout, seat_poses(layout, site.id))
        eye = np.asarray(site.seat.eyes, np.float64)
        for other in layout.sites:
            if other.id == site.id:
                continue
            to = np.asarray(other.seat.eyes, np.float64) - eye
            hit = cast(scene, Ray(eye, to / np.linalg.norm(to)))
            assert (hit.name, hit.site) == ("head", other.id), (site.id, other.id, hit)


def pictures_in_view(layout: SessionLayout, site: Site) -> list[tuple[float, float, float]]:
    """The framed pictures whose centre the site's viewer sees through its window, unhidden."""
    r = layout.room
    scene = room_scene(layout, seat_poses(layout, site.id))
    eye = np.asarray(site.seat.eyes, np.float64)
    seen = []
    for colour, centre, _ in wall_hangings(r.width, r.depth):
        p = np.asarray(centre, np.float64)
        on_screen = on_screen_point(site.default_viewer_eye(), to_display(site, p))
        if colour != FRAME or on_screen is None:
            continue
        if abs(on_screen[0]) < site.display.width / 2 and abs(on_screen[1]) < site.display.height / 2:
            hit = cast(scene, Ray(eye, (p - eye) / np.linalg.norm(p - eye)))
            # the frame's centre is behind its picture, a couple of centimetres nearer
            if hit.name == "wall" and hit.t == pytest.approx(np.linalg.norm(p - eye), abs=0.03):
                seen.append(centre)
    return seen


def test_both_pictures_behind_the_other_are_in_the_window_and_unhidden():
    layout = LAYOUTS["default"]
    for site in layout.sites:
        seen = pictures_in_view(layout, site)
        assert len(seen) == 2 and all(np.dot(np.asarray(c) - site.seat.eyes, site.seat.facing) > 0 for c in seen), \
            (site.id, seen)


def test_every_seat_of_the_round_table_sees_a_picture():
    layout = LAYOUTS["three-sites"]
    assert all(pictures_in_view(layout, site) for site in layout.sites)


@pytest.mark.parametrize("width,depth", [(4.0, 5.0), (1.0, 1.0), (2.0, 1.5), (30.0, 40.0)])
def test_the_table_stands_inside_the_room_on_the_floor(width, depth):
    boxes = [(np.asarray(c), np.asarray(s)) for name, c, s in furniture(width, depth, 0.74) if name == "table"]
    lo = np.min([c - s / 2 for c, s in boxes], axis=0)
    hi = np.max([c + s / 2 for c, s in boxes], axis=0)
    assert lo[0] > -width / 2 and hi[0] < width / 2 and lo[2] > -depth / 2 and hi[2] < depth / 2
    assert lo[1] == pytest.approx(0.0) and hi[1] == pytest.approx(0.74)
    assert len(boxes) == 5  # the top and four legs
