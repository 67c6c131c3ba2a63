"""A bundled layout named on the command line (`--layout three-sites`) is found for the camera too."""

from gazelink.protocol.layout import load_layout
from gazelink.sender.camera_config import CameraConfig, load_camera_config


def test_a_bundled_layout_by_name_gives_its_camera(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no file of that name here
    site = load_layout("three-sites").sites[0].id
    assert isinstance(load_camera_config("three-sites", site), CameraConfig)
