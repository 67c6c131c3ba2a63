import numpy as np
import pytest

from gazelink.protocol.layout import LayoutError, default_layout_text, load_layout, parse_layout


def test_default_layout_two_sites_face_each_other():
    layout = load_layout()
    a, b = layout.site("a"), layout.site("b")
    ab = np.subtract(b.seat.eyes, a.seat.eyes)
    assert np.allclose(a.seat.facing, ab / np.linalg.norm(ab))
    assert np.allclose(b.seat.facing, -ab / np.linalg.norm(ab))


def test_display_pose_is_a_right_handed_frame_facing_the_viewer():
    site = load_layout().site("a")
    centre, rot = site.display_pose()
    assert np.allclose(rot.T @ rot, np.eye(3)) and np.isclose(np.linalg.det(rot), 1.0)
    eye_room = centre + rot @ site.default_viewer_eye()
    assert np.allclose(eye_room, site.seat.eyes)
    assert rot[:, 2] @ site.seat.facing == pytest.approx(-1.0)


def test_head_rotation_maps_forward_to_facing_and_x_to_the_left():
    for seat in load_layout().seats:
        r = seat.head_rotation
        assert np.allclose(r @ [0, 0, 1], seat.facing)
        right = np.cross(seat.facing, [0, 1, 0])
        assert np.allclose(r @ [1, 0, 0], -right)


@pytest.mark.parametrize("old,new,key", [
    ("width = 4.0", "width = -4.0", "room.width"),
    ("height = 2.7", 'height = "tall"', "room.height"),
    ('id = "a"', 'id = "A site"', "site[0].id"),
    ('seat = "north"', 'seat = "nowhere"', "site[1].seat"),
    ('seat = "north"', 'seat = "south"', "site[1].seat"),
    ("eyes = [0.0, 1.20, 0.35]", "eyes = [0.0, 1.20]", "seat[0].eyes"),
    ("distance = 0.65, drop", "distance = nan, drop", "site[0].display.distance"),
])
def test_bad_values_name_their_key_and_file(old, new, key):
    text = default_layout_text().replace(old, new, 1)
    with pytest.raises(LayoutError) as err:
        parse_layout(text, "my.toml")
    assert key in str(err.value) and "my.toml" in str(err.value)


def test_unreadable_and_invalid_files(tmp_path):
    with pytest.raises(LayoutError, match="cannot read"):
        load_layout(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[room\n")
    with pytest.raises(LayoutError, match="not valid TOML"):
        load_layout(bad)


@pytest.mark.parametrize("top", ['seat = ["x", "y"]', 'site = "a"', "seat = 3", 'site = [{id = "a"}, "b"]'])
def test_seat_and_site_that_are_not_arrays_of_tables_are_named(top):
    text = top + "\n[room]\nwidth = 4.0\ndepth = 4.0\nheight = 2.5\ntable_height = 0.75\n"
    with pytest.raises(LayoutError, match=r"(seat|site): expected \[\[(seat|site)\]\] tables"):
        parse_layout(text, "x.toml")


def test_a_site_whose_seat_is_not_a_name_is_named():
    with pytest.raises(LayoutError, match=r"site\[0\].seat: no seat named \[\]"):
        parse_layout(default_layout_text().replace('seat = "south"', "seat = []", 1), "x.toml")
