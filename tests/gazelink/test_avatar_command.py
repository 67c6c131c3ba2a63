"""`gazelink avatar check`: the report and contact sheet for good files; one line and exit 2
naming what is missing for bad ones (real files, and derived files edited the way a broken
exporter would leave them)."""

import json
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import cv2
import pytest

ASSETS = Path(__file__).parents[1] / "assets" / "avatars"


def check(path, *extra, cwd=None):
    return subprocess.run([sys.executable, "-m", "gazelink", "avatar", "check", str(path), *extra],
                          capture_output=True, text=True, timeout=120, cwd=cwd)


def glb_parts(data: bytes) -> tuple[dict, bytes]:
    n = struct.unpack_from("<I", data, 12)[0]
    return json.loads(data[20:20 + n]), data[20 + n:]


def glb_with(data: bytes, doc: dict) -> bytes:
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    rest = glb_parts(data)[1]
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + rest
    return b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body


def edited(tmp_path, name, change, suffix=".vrm"):
    data = (ASSETS / "derived" / name).read_bytes()
    doc = glb_parts(data)[0]
    change(doc)
    out = tmp_path / f"edited{suffix}"
    out.write_bytes(glb_with(data, doc))
    return out


def test_a_good_vrm_is_described_and_its_sheet_written(tmp_path):
    sheet = tmp_path / "sheet.png"
    run = check(ASSETS / "derived" / "vrm0_materials_face.vrm", "--sheet", str(sheet))
    assert run.returncode == 0, run.stderr
    out = run.stdout
    assert "format: VRM 0.x, facing -z (turned to +z)" in out
    assert "they turn by their bones" in out and "lookAt: bone, limits" in out
    assert "blinks: left lid" in out and "right lid" in out
    # bone eyes aim exactly within the file's limits: straight ahead and at the viewer, 0.0° off
    assert "open 0.0°, 0.0°" in out and "at the viewer 0.0°, 0.0°" in out
    img = cv2.imread(str(sheet))
    assert img.shape == (640, 1280, 3)
    # it will not overwrite without --force
    again = check(ASSETS / "derived" / "vrm0_materials_face.vrm", "--sheet", str(sheet))
    assert again.returncode == 2 and "--force" in again.stderr


def test_gltf_with_external_buffer_and_expression_lookat(tmp_path):
    run = check(ASSETS / "derived" / "vrm1_example_face.gltf", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert "lookAt: expression" in run.stdout and "both eyes together" in run.stdout
    assert (tmp_path / "vrm1_example_face.gltf.contact.png").exists()


def test_gltf_without_its_bin_names_the_file(tmp_path):
    shutil.copy(ASSETS / "derived" / "vrm1_example_face.gltf", tmp_path)
    run = check(tmp_path / "vrm1_example_face.gltf", cwd=tmp_path)
    assert run.returncode == 2 and "'vrm1_example_face.bin' is not beside the .gltf" in run.stderr


def one_line_error(run):
    assert run.returncode == 2, run.stdout + run.stderr
    assert "Traceback" not in run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize("name, message", [
    ("vrm1_example.vrm", "no blink for the left eye: expression blinkLeft or blink moves no vertex"),
    ("vrm0_materials.vrm", "no blink for the left eye: blend shape group blink_l or blink"),
    ("vrm0_suzanne.vrm", "no blink for the right eye"),  # the real file has Blink_L only
])
def test_real_files_without_a_face_are_refused_in_one_line(tmp_path, name, message):
    assert message in one_line_error(check(ASSETS / name, cwd=tmp_path))


def test_no_eyes(tmp_path):
    def drop(doc):
        doc["extensions"]["VRMC_vrm"]["humanoid"]["humanBones"].pop("leftEye")
    line = one_line_error(check(edited(tmp_path, "vrm1_robot_face.vrm", drop), cwd=tmp_path))
    assert "no eyes: missing the VRMC_vrm humanoid leftEye bone" in line


def test_eye_bones_that_move_nothing(tmp_path):
    # as in the real Example file: eye bones with no eye geometry, and lookAt by bone
    def bone(doc):
        doc["extensions"]["VRMC_vrm"]["lookAt"]["type"] = "bone"
        for look in ("lookUp", "lookDown", "lookLeft", "lookRight"):
            doc["extensions"]["VRMC_vrm"]["expressions"]["preset"].pop(look)
        for e in ("Eyeball_L", "Eyeball_R"):
            node = next(n for n in doc["nodes"] if n.get("name") == e)
            node.pop("mesh")
    data = (ASSETS / "derived" / "vrm1_example_face.gltf").read_text()
    doc = json.loads(data)
    bone(doc)
    shutil.copy(ASSETS / "derived" / "vrm1_example_face.bin", tmp_path)
    path = tmp_path / "vrm1_example_face.gltf"
    path.write_text(json.dumps(doc))
    line = one_line_error(check(path, cwd=tmp_path))
    assert "the leftEye bone moves no geometry" in line


def test_out_of_range_indices(tmp_path):
    def node(doc):
        doc["extensions"]["VRMC_vrm"]["expressions"]["preset"]["blinkLeft"]["morphTargetBinds"][0]["node"] = 999
    line = one_line_error(check(edited(tmp_path, "vrm1_robot_face.vrm", node), cwd=tmp_path))
    assert "expression blinkLeft bind 0 names node 999" in line

    def target(doc):
        group = next(g for g in doc["extensions"]["VRM"]["blendShapeMaster"]["blendShapeGroups"]
                     if g["presetName"] == "blink")
        group["binds"][-1]["index"] = 7
    line = one_line_error(check(edited(tmp_path, "vrm0_materials_face.vrm", target), cwd=tmp_path))
    assert "binds morph target 7 of mesh" in line and "which has 1 targets" in line

    def accessor(doc):
        doc["meshes"][-1]["primitives"][0]["attributes"]["POSITION"] = 10_000
    line = one_line_error(check(edited(tmp_path, "arkit_face.glb", accessor, ".glb"), cwd=tmp_path))
    assert "names accessor 10000" in line


# Draco, and the two that three.js's facecap.glb (the ARKit face) requires: refused, not decoded
# (tests/assets/avatars/README.md says why)
@pytest.mark.parametrize("extension", ["KHR_draco_mesh_compression", "EXT_meshopt_compression",
                                       "KHR_texture_basisu"])
def test_unsupported_required_extension(tmp_path, extension):
    def compressed(doc):
        doc["extensionsRequired"] = [extension]
    line = one_line_error(check(edited(tmp_path, "vrm1_robot_face.vrm", compressed), cwd=tmp_path))
    assert f"requires extension {extension}, which gazelink does not support" in line


def test_not_gltf_at_all(tmp_path):
    bad = tmp_path / "avatar.vrm"
    bad.write_bytes(b"\x89PNG not an avatar")
    assert "neither binary glTF nor glTF JSON" in one_line_error(check(bad, cwd=tmp_path))
    assert "no such avatar file" in one_line_error(check(tmp_path / "none.vrm", cwd=tmp_path))
