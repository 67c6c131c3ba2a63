import json
import struct
import subprocess
import sys

import numpy as np
import pygltflib
import pytest

from gazelink.models.avatar import build_default_avatar
from gazelink.models.gltf import AvatarError, avatar_to_glb, default_avatar_path, load_avatar, load_default_avatar

BUILT = build_default_avatar()


def glb_json(data: bytes) -> dict:
    length = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + length])


def test_committed_glb_matches_the_generator():
    committed = default_avatar_path().read_bytes()
    fresh = avatar_to_glb(BUILT)
    assert glb_json(committed) == glb_json(fresh)
    loaded = load_default_avatar()
    for a, b in ((loaded.head, BUILT.head), (loaded.eyeball_left, BUILT.eyeball_left)):
        assert np.array_equal(a.indices, b.indices)
        assert np.allclose(a.positions, b.positions, atol=1e-6)
        assert np.allclose(a.deltas, b.deltas, atol=1e-6)
    assert np.allclose(loaded.head.colors, BUILT.head.colors, atol=1e-6)  # eyeballs are shaded procedurally
    assert np.allclose(loaded.eye_centres, BUILT.eye_centres)
    assert loaded.eye.radius == pytest.approx(BUILT.eye.radius, rel=1e-6)


def test_default_glb_has_named_eye_nodes_and_one_blink_target_per_eye():
    doc = glb_json(default_avatar_path().read_bytes())
    names = [n["name"] for n in doc["nodes"]]
    assert "LeftEye" in names and "RightEye" in names
    head = next(m for m in doc["meshes"] if m["name"] == "Head")
    assert head["extras"]["targetNames"] == ["Blink_L", "Blink_R"]
    assert len(head["primitives"][0]["targets"]) == 2


def test_generator_is_deterministic():
    assert avatar_to_glb(build_default_avatar()) == avatar_to_glb(build_default_avatar())


def renamed(tmp_path, targets=None, eyes=None, drop_target=None):
    g = pygltflib.GLTF2().load(str(default_avatar_path()))
    if targets:
        g.meshes[0].extras = {"targetNames": targets}
    if drop_target is not None:
        names = list(g.meshes[0].extras["targetNames"])
        names.pop(drop_target)
        g.meshes[0].extras = {"targetNames": names}
        g.meshes[0].primitives[0].targets.pop(drop_target)
    for node in g.nodes:
        if eyes and node.name in eyes:
            node.name = eyes[node.name]
    path = tmp_path / "avatar.glb"
    g.save(str(path))
    return path


def test_arkit_style_names_are_understood(tmp_path):
    path = renamed(tmp_path, targets=["eyeBlinkLeft", "eyeBlinkRight"], eyes={"LeftEye": "Eye_L", "RightEye": "Eye_R"})
    model = load_avatar(path)
    assert np.allclose(model.head.deltas, BUILT.head.deltas, atol=1e-6)
    assert np.allclose(model.eye_centres, BUILT.eye_centres)


def test_missing_parts_are_named(tmp_path):
    with pytest.raises(AvatarError, match="no blink for the right eye.*Blink_R") as err:
        load_avatar(renamed(tmp_path, drop_target=1))
    assert "found: Blink_L" in str(err.value)
    with pytest.raises(AvatarError, match="no eyes: missing the leftEye node"):
        load_avatar(renamed(tmp_path, eyes={"LeftEye": "Something"}))


def test_corrupt_and_missing_files(tmp_path):
    bad = tmp_path / "bad.glb"
    bad.write_bytes(default_avatar_path().read_bytes()[:5000])
    with pytest.raises(AvatarError, match=str(bad)):
        load_avatar(bad)
    with pytest.raises(AvatarError, match="no such avatar file"):
        load_avatar(tmp_path / "none.glb")


def test_receive_refuses_a_bad_avatar_in_one_line(tmp_path):
    path = renamed(tmp_path, drop_target=0)
    run = subprocess.run([sys.executable, "-m", "gazelink", "receive", "--site", "a", "--peer", "b=tcp://127.0.0.1:5999",
                          "--avatar", str(path), "--duration", "1", "--video", str(tmp_path / "x.mp4")],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert "no blink for the left eye" in run.stderr


def damaged(tmp_path, change):
    g = pygltflib.GLTF2().load(str(default_avatar_path()))
    change(g)
    path = tmp_path / "damaged.glb"
    g.save(str(path))
    return path


def _mesh(g):
    g.nodes[1].mesh = 99


def _child(g):
    g.nodes[0].children = [1, 99]


def _material(g):
    g.meshes[0].primitives[0].material = 7


def _cycle(g):
    g.nodes[1].children = [0]


def _scene(g):
    g.scenes[0].nodes = [42]


@pytest.mark.parametrize("change,reason", [
    (_mesh, "node 1's mesh 99 is out of range"), (_child, "node 0's child 99 is out of range"),
    (_material, "mesh 0's material 7 is out of range"), (_cycle, "own ancestor|more than one parent"),
    (_scene, "scene 0's node 42 is out of range"),
])
def test_out_of_range_indices_are_named(tmp_path, change, reason):
    with pytest.raises(AvatarError, match=reason):
        load_avatar(damaged(tmp_path, change))


def _targets_not_names(g):
    g.meshes[0].extras = {"targetNames": [-1, "Blink_R"]}


def _no_triangles(g):
    g.meshes[2].primitives[0].mode = 1  # lines


def _short_normals(g):
    g.meshes[0].primitives[0].attributes.NORMAL = 9  # an eyeball's 425 normals for the head's vertices


def _negative_offset(g):
    g.accessors[0].byteOffset = -4


def _bad_translation(g):
    g.nodes[1].translation = ["x", 0, 0]


@pytest.mark.parametrize("change,reason", [
    (_targets_not_names, "targetNames is not a list of names"), (_no_triangles, "no triangle primitives"),
    (_short_normals, "NORMAL \\(accessor 9\\) has 425 entries"), (_negative_offset, "bad offset"),
    (_bad_translation, "translation is not 3 numbers"),
])
def test_what_the_property_tests_found_is_named(tmp_path, change, reason):
    with pytest.raises(AvatarError, match=reason):
        load_avatar(damaged(tmp_path, change))
