"""The [camera] tables of a session layout file: defaults, per-site overrides, and one message
naming the file and the key for a typo, a wrong type or a value out of range."""

import pytest

from gazelink.protocol.layout import default_layout_text
from gazelink.sender.camera_config import CameraConfig, CameraConfigError, load_camera_config


def layout_with(tmp_path, camera: str):
    path = tmp_path / "room.toml"
    path.write_text(default_layout_text() + "\n" + camera)
    return path


def test_no_table_is_the_default_camera(tmp_path):
    assert load_camera_config(layout_with(tmp_path, ""), "a") == CameraConfig()
    assert load_camera_config(None, "a") == CameraConfig()


def test_a_sites_own_table_wins_over_the_shared_one(tmp_path):
    path = layout_with(tmp_path, "[camera]\nhfov_deg = 70\npitch_deg = 5.0\n\n[camera.a]\npitch_deg = 8.0\n"
                                 "position = [0.0, 0.2, 0.01]\n")
    a, b = load_camera_config(path, "a"), load_camera_config(path, "b")
    assert (a.hfov_deg, a.pitch_deg, a.position) == (70.0, 8.0, (0.0, 0.2, 0.01))
    assert (b.hfov_deg, b.pitch_deg, b.position) == (70.0, 5.0, None)


@pytest.mark.parametrize("camera,message", [
    ("[camera]\nhfov = 70\n", "camera.hfov: unknown key (camera takes width, height, fps, hfov_deg"),
    ("[camera.b]\npitch = 8\n", "camera.b.pitch: unknown key (camera.b takes width"),  # another site's table too
    ("[camera]\nwidth = 640.5\n", "camera.width: expected an integer, got a number (640.5)"),
    ("[camera]\nmirrored = 1\n", "camera.mirrored: expected true or false, got an integer (1)"),
    ("[camera]\nfps = 0\n", "camera.fps: 0.0 is outside 1.0 .. 1000.0"),
    ("[camera.a]\nposition = [0.0, 0.2]\n", "camera.a.position: expected an array of length 3, got 2"),
    ("[camera]\ndistortion = [0.1, 0.2]\n", "camera.distortion: expected 4, 5 or 8 numbers"),
    ("[camera]\nfx = 520.0\n", "camera: give all of fx, fy, cx, cy (a calibration) or none of them"),
])
def test_a_bad_table_names_the_file_and_the_key(tmp_path, camera, message):
    path = layout_with(tmp_path, camera)
    with pytest.raises(CameraConfigError) as err:
        load_camera_config(path, "a")
    assert str(err.value).startswith(f"{path}: {message}")
