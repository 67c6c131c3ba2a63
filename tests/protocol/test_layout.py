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
    with pytest.raises(LayoutError,
                       match=r"x\.toml: (seat|site)(\[\d\])?(\.seat)?: (expected (a table|an array)|missing)"):
        parse_layout(text, "x.toml")


def test_a_site_whose_seat_is_not_a_name_is_named():
    with pytest.raises(LayoutError, match=r"site\[0\]\.seat: expected a string, got an array"):
        parse_layout(default_layout_text().replace('seat = "south"', "seat = []", 1), "x.toml")


@pytest.mark.parametrize("old,new,message", [
    ("width = 4.0", "widht = 4.0", "room.widht: unknown key (room takes width, depth, height, table_height)"),
    ("[room]", 'colour = "red"\n[room]', "colour: unknown key (the file takes room, seat, site, camera)"),
    ("drop = 0.03 }", "drop = 0.03, tilt = 5.0 }", "site[0].display.tilt: unknown key"),
    ("yaw_deg = 180.0", "yaw = 180.0", "seat[0].yaw: unknown key"),
    ('name = "south"', "name = 5", "seat[0].name: expected a string, got an integer (5)"),
    ("height = 2.7", "height = true", "room.height: expected a number, got true or false (True)"),
    ("table_height = 0.74\n", "", "room.table_height: missing"),
    ('display_name = "Site A"', "display_name = 5", "site[0].display_name: expected a string, got an integer (5)"),
])
def test_typos_and_wrong_types_name_the_file_and_the_key(old, new, message):
    text = default_layout_text().replace(old, new, 1)
    assert text != default_layout_text()
    with pytest.raises(LayoutError) as err:
        parse_layout(text, "my.toml")
    assert str(err.value).startswith(f"my.toml: {message}")


def test_an_integer_is_a_number_and_the_bundled_layouts_read():
    layout = parse_layout(default_layout_text().replace("width = 4.0", "width = 4", 1), "my.toml")
    assert layout.room.width == 4.0 and isinstance(layout.room.width, float)
    assert len(load_layout("three-sites").sites) == 3


def test_the_senders_camera_table_belongs_to_the_file():
    text = default_layout_text() + "\n[camera]\nhfov_deg = 70.0\n\n[camera.a]\npitch_deg = 8.0\n"
    assert parse_layout(text, "my.toml").site_ids() == ["a", "b"]
    with pytest.raises(LayoutError, match=r"my\.toml: camera: expected a table"):
        parse_layout(default_layout_text().replace("[room]", "camera = 3\n[room]", 1), "my.toml")
