"""Derive whole-face test avatars from the real VRM files in tests/assets/avatars/.

The real files (MIT, VRM Add-on for Blender test assets) bring real exporters' JSON — humanoid
bone maps, blend-shape groups and expressions, lookAt maps, skins, MToon materials, textures —
but none has a face whose eyes move and whose lids close on both eyes. This script keeps each
file as it is and *adds* a face made by our own generator (models.avatar: head, lids, eyeballs),
placed on the file's own head and eye bones and bound the way that file's format binds things:

- `vrm0_suzanne_face.vrm`   VRM 0.x; eyeballs as meshes under the eye bones; lids bound by the
  `blink_l` / `blink_r` groups (per mesh, weight 100), next to the file's own Suzanne `Blink_L`;
  Suzanne is shrunk to a hat (her bind then blinks the hat too: a bind on another mesh).
- `vrm0_materials_face.vrm` VRM 0.x, the skinned, textured file; face, lids and eyeballs as one
  *skinned* mesh (eyeballs weighted to the eye bones), one both-eye `blink` group at weight 75.
- `vrm1_robot_face.vrm`     VRM 1.0; the file's own eye meshes (axis gizmos) under its eye bones,
  moved to human eye positions, turn with them; each lid is its own node, bound by
  `blinkLeft` / `blinkRight` morphTargetBinds.
- `vrm1_example_face.gltf`  VRM 1.0 as `.gltf` with an external `.bin` (converted here); lookAt
  of type expression: lookUp/Down/Left/Right bind eyeball morph targets that turn the eyes 30°.
- `arkit_face.glb`          plain glTF with ARKit names: one face mesh whose targets
  `eyeBlinkLeft/Right` and `eyeLook{In,Out,Up,Down}{Left,Right}` close the lids and turn each eye.

Run `python -m tests.support.derive_avatars` to rewrite them (deterministic).
"""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path
from typing import Any

import numpy as np

from gazelink.models.avatar import EyeSpec, _face, upper_lid
from gazelink.models.geometry import Mesh, merge, uv_sphere
from gazelink.models.gltf_document import GltfDocument, node_matrix

ASSETS = Path(__file__).resolve().parents[1] / "assets" / "avatars"
DERIVED = ASSETS / "derived"
LOOK_DEG = 30.0


class Writer:
    """A real glTF document with things appended (JSON and one binary buffer)."""

    def __init__(self, source: Path) -> None:
        d = GltfDocument(source)
        self.doc: dict[str, Any] = json.loads(json.dumps(d.doc))
        self.blob = bytearray(d.buffers[0]) if d.buffers else bytearray()
        self.world = d.world_matrices()
        if not self.doc.get("buffers"):
            self.doc["buffers"] = [{"byteLength": 0}]

    def recompute_world(self) -> None:
        """World matrices again, after an edit to the copied nodes."""
        self.world = {}
        stack = [(i, np.eye(4)) for i in self.doc["scenes"][self.doc.get("scene", 0)]["nodes"]]
        while stack:
            i, parent = stack.pop()
            self.world[i] = parent @ node_matrix(self.doc["nodes"][i])
            stack += [(c, self.world[i]) for c in self.doc["nodes"][i].get("children", [])]

    def accessor(self, array: np.ndarray, kind: str, minmax: bool = False) -> int:
        data = np.ascontiguousarray(array)
        while len(self.blob) % 4:
            self.blob.append(0)
        views = self.doc.setdefault("bufferViews", [])
        views.append({"buffer": 0, "byteOffset": len(self.blob), "byteLength": data.nbytes})
        self.blob += data.tobytes()
        ctype = {np.dtype("f4"): 5126, np.dtype("u4"): 5125, np.dtype("u2"): 5123, np.dtype("u1"): 5121}[data.dtype]
        acc: dict[str, Any] = {"bufferView": len(views) - 1, "componentType": ctype, "count": len(data), "type": kind}
        if minmax:
            acc["min"] = [float(v) for v in data.min(axis=0)]
            acc["max"] = [float(v) for v in data.max(axis=0)]
        self.doc.setdefault("accessors", []).append(acc)
        return len(self.doc["accessors"]) - 1

    def material(self, name: str) -> int:
        mats = self.doc.setdefault("materials", [])
        mats.append({"name": name, "pbrMetallicRoughness": {"metallicFactor": 0.0, "roughnessFactor": 0.8}})
        return len(mats) - 1

    def mesh(self, name: str, mesh: Mesh, targets: list[tuple[str, np.ndarray]], material: int,
             skin: tuple[np.ndarray, np.ndarray] | None = None) -> int:
        attrs = {"POSITION": self.accessor(mesh.positions.astype("f4"), "VEC3", True),
                 "NORMAL": self.accessor(mesh.normals.astype("f4"), "VEC3"),
                 "COLOR_0": self.accessor(mesh.colors.astype("f4"), "VEC3")}
        if skin is not None:
            attrs["JOINTS_0"] = self.accessor(skin[0].astype("u2"), "VEC4")
            attrs["WEIGHTS_0"] = self.accessor(skin[1].astype("f4"), "VEC4")
        prim: dict[str, Any] = {"attributes": attrs, "material": material,
                                "indices": self.accessor(mesh.indices.reshape(-1).astype("u4"), "SCALAR")}
        if targets:
            prim["targets"] = [{"POSITION": self.accessor(t.astype("f4"), "VEC3", True)} for _, t in targets]
        entry: dict[str, Any] = {"name": name, "primitives": [prim]}
        if targets:
            entry["extras"] = {"targetNames": [n for n, _ in targets]}
            entry["weights"] = [0.0] * len(targets)
        self.doc.setdefault("meshes", []).append(entry)
        return len(self.doc["meshes"]) - 1

    def node(self, name: str, parent: int | None, **fields: Any) -> int:
        nodes = self.doc["nodes"]
        nodes.append({"name": name, **fields})
        index = len(nodes) - 1
        if parent is None:
            self.doc["scenes"][self.doc.get("scene", 0)]["nodes"].append(index)
        else:
            nodes[parent].setdefault("children", []).append(index)
        return index

    def _finish(self) -> None:
        while len(self.blob) % 4:
            self.blob.append(0)
        self.doc["buffers"] = [{"byteLength": len(self.blob)}]

    def glb(self, path: Path) -> None:
        self._finish()
        text = json.dumps(self.doc, separators=(",", ":")).encode()
        text += b" " * (-len(text) % 4)
        body = (struct.pack("<II", len(text), 0x4E4F534A) + text
                + struct.pack("<II", len(self.blob), 0x004E4942) + self.blob)
        path.write_bytes(b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body)

    def gltf(self, path: Path) -> None:
        self._finish()
        bin_path = path.with_suffix(".bin")
        self.doc["buffers"][0]["uri"] = bin_path.name
        bin_path.write_bytes(bytes(self.blob))
        path.write_text(json.dumps(self.doc, indent=1))


def _to_file(m: Mesh, facing: float, origin: np.ndarray) -> Mesh:
    """Head frame (+z forward, x the avatar's left) -> the file's frame (VRM 0.x faces -z)."""
    t = np.diag([facing, 1.0, facing, 1.0])
    t[:3, 3] = origin
    return m.transformed(t)


def _eyeball(eye: EyeSpec) -> Mesh:
    """An eyeball whose colours show the line of sight (+z): sclera, brown iris, pupil."""
    ball = uv_sphere(eye.radius, 16, 24)
    angle = np.degrees(np.arccos(np.clip(ball.positions[:, 2] / eye.radius, -1, 1)))
    colours = np.where((angle < eye.pupil_angle_deg)[:, None], [0.02, 0.02, 0.03],
                       np.where((angle < eye.iris_angle_deg)[:, None], [0.33, 0.22, 0.13], [0.93, 0.91, 0.88]))
    return Mesh.build(ball.positions, ball.normals, colours, ball.indices)


def _turned(points: np.ndarray, yaw: float, pitch: float) -> np.ndarray:
    y, p = math.radians(yaw), math.radians(pitch)
    ry = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
    rx = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])
    return points @ (ry @ rx).T


class Face:
    """Our generated face at a file's eye positions, in the file's frame."""

    def __init__(self, w: Writer, eyes: tuple[int, int], facing: float) -> None:
        self.w, self.facing = w, facing
        self.centres = np.array([w.world[e][:3, 3] for e in eyes])
        self.origin = self.centres.mean(axis=0)
        half = float(np.linalg.norm(self.centres[0] - self.centres[1]) / 2)
        self.eye = EyeSpec(half_ipd=half)
        self.local = np.array([[half, 0.0, 0.0], [-half, 0.0, 0.0]])  # head frame: left eye at +x

    def file(self, m: Mesh) -> Mesh:
        return _to_file(m, self.facing, self.origin)

    def skin_mesh(self) -> Mesh:
        return self.file(_face(self.eye, self.local))

    def lid(self, side: int) -> tuple[Mesh, np.ndarray]:
        """One eye's upper lid, open at rest, and its blink target (closed − open); the lower
        lids are part of the face."""
        shift = np.eye(4)
        shift[:3, 3] = self.local[side]
        up = upper_lid(self.eye).transformed(shift)
        opened = Mesh.build(up.positions + up.deltas[0], up.normals + up.normal_deltas[0], up.colors, up.indices)
        flip = np.diag([self.facing, 1.0, self.facing])
        return self.file(opened), -up.deltas[0] @ flip.T

    def eyeball_at(self, side: int, local: bool) -> Mesh:
        """An eyeball centred on its eye (local: around the origin, in the file's axes)."""
        ball = _eyeball(self.eye)
        if local:
            return _to_file(ball, self.facing, np.zeros(3))
        shift = np.eye(4)
        shift[:3, 3] = self.local[side]
        return self.file(ball.transformed(shift))


def _rotation_only(m: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = m[:3, :3]
    return out


def _vrm0_bone(ext: dict[str, Any], bone: str) -> int:
    return next(b["node"] for b in ext["humanoid"]["humanBones"] if b["bone"] == bone)


def suzanne_vrm0() -> None:
    w = Writer(ASSETS / "vrm0_suzanne.vrm")
    ext = w.doc["extensions"]["VRM"]
    eyes = (_vrm0_bone(ext, "leftEye"), _vrm0_bone(ext, "rightEye"))
    head = _vrm0_bone(ext, "head")
    face = Face(w, eyes, -1.0)
    skin = w.material("skin")
    w.node("Face", head, mesh=w.mesh("Face", face.skin_mesh().transformed(np.linalg.inv(w.world[head])), [], skin))
    groups = {g["presetName"]: g for g in ext["blendShapeMaster"]["blendShapeGroups"]}
    for side, eye in enumerate(eyes):
        lid, target = face.lid(side)
        inv = np.linalg.inv(w.world[head])
        mesh = w.mesh(f"Lid_{'LR'[side]}", lid.transformed(inv), [("close", target @ inv[:3, :3].T)], skin)
        w.node(f"Lid_{'LR'[side]}", head, mesh=mesh)
        groups[("blink_l", "blink_r")[side]]["binds"].append({"mesh": mesh, "index": 0, "weight": 100.0})
        ball = face.eyeball_at(side, local=True)
        to_eye = _rotation_only(np.linalg.inv(w.world[eye]))
        w.node(f"Eyeball_{'LR'[side]}", eye, mesh=w.mesh(f"Eyeball_{'LR'[side]}", ball.transformed(to_eye), [], skin))
    # the file's own Suzanne becomes a hat: her Blink_L bind then blinks the hat as well
    suzanne = next(i for i, n in enumerate(w.doc["nodes"]) if n.get("name") == "Suzanne")
    w.doc["nodes"][suzanne].update(scale=[0.06, 0.06, 0.06], translation=[0.0, 0.23, 0.0])
    w.glb(DERIVED / "vrm0_suzanne_face.vrm")


def materials_vrm0() -> None:
    w = Writer(ASSETS / "vrm0_materials.vrm")
    ext = w.doc["extensions"]["VRM"]
    eyes = (_vrm0_bone(ext, "leftEye"), _vrm0_bone(ext, "rightEye"))
    head = _vrm0_bone(ext, "head")
    # the file's material panels (1 m squares) stand in the plane of the eyes: bring the eyes,
    # and so the face, 0.25 m in front of them (VRM 0.x faces -z)
    for eye in eyes:
        t = w.doc["nodes"][eye].setdefault("translation", [0.0, 0.0, 0.0])
        w.doc["nodes"][eye]["translation"] = [t[0], t[1], t[2] - 0.25]
    w.recompute_world()
    face = Face(w, eyes, -1.0)
    lids = [face.lid(s) for s in (0, 1)]
    balls = [face.eyeball_at(s, local=False) for s in (0, 1)]
    parts = [face.skin_mesh(), lids[0][0], lids[1][0], balls[0], balls[1]]
    whole = merge(parts)
    counts = [len(p.positions) for p in parts]
    target = np.concatenate([np.zeros((counts[0], 3)), lids[0][1], lids[1][1], np.zeros((counts[3] + counts[4], 3))])
    joint = np.concatenate([np.full(sum(counts[:3]), 0), np.full(counts[3], 1), np.full(counts[4], 2)])
    joints = np.zeros((len(joint), 4), np.uint16)
    joints[:, 0] = joint
    weights = np.zeros((len(joint), 4), np.float32)
    weights[:, 0] = 1.0
    ibm = np.stack([np.linalg.inv(w.world[n]).T for n in (head, *eyes)]).astype("f4").reshape(-1, 16)
    skins = w.doc.setdefault("skins", [])
    skins.append({"joints": [head, *eyes], "inverseBindMatrices": w.accessor(ibm, "MAT4"), "skeleton": head})
    mesh = w.mesh("Face", whole, [("Blink", target * (1 / 0.75))], w.material("skin"), (joints, weights))
    w.node("Face", None, mesh=mesh, skin=len(skins) - 1)
    groups = ext["blendShapeMaster"]["blendShapeGroups"]
    blink = next(g for g in groups if g["presetName"] == "blink")
    blink["binds"].append({"mesh": mesh, "index": 0, "weight": 75.0})  # target scaled so 75 closes
    w.glb(DERIVED / "vrm0_materials_face.vrm")


def robot_vrm1() -> None:
    w = Writer(ASSETS / "vrm1_robot.vrm")
    ext = w.doc["extensions"]["VRMC_vrm"]
    bones = ext["humanoid"]["humanBones"]
    eyes = (bones["leftEye"]["node"], bones["rightEye"]["node"])
    head = bones["head"]["node"]
    # the robot's own eye meshes hang under its eye bones, a head's width apart: bring the bones
    # to human eyes and centre each eye mesh on its bone, so the bone turns it in place
    for side, eye in enumerate(eyes):
        w.doc["nodes"][eye]["translation"] = [(0.0315, -0.0315)[side], 0.1, 0.0]
        for child in w.doc["nodes"][eye].get("children", []):
            # its eye mesh is its 25 cm axis gizmo (every bone wears one): shrunk to eye size
            w.doc["nodes"][child].update(translation=[0.0, 0.0, 0.0], scale=[0.08, 0.08, 0.08])
    # every bone wears the same gizmo; near the face they would hide it
    for n in w.doc["nodes"]:
        if n.get("mesh") is not None and n.get("name") not in ("Eye.L", "Eye.R"):
            n["scale"] = [0.15, 0.15, 0.15]
    w.recompute_world()
    face = Face(w, eyes, 1.0)
    skin = w.material("skin")
    inv = np.linalg.inv(w.world[head])
    w.node("Face", head, mesh=w.mesh("Face", face.skin_mesh().transformed(inv), [], skin))
    preset = ext["expressions"]["preset"]
    for side in (0, 1):
        lid, target = face.lid(side)
        mesh = w.mesh(f"Lid_{'LR'[side]}", lid.transformed(inv), [("close", target @ inv[:3, :3].T)], skin)
        node = w.node(f"Lid_{'LR'[side]}", head, mesh=mesh)
        preset[("blinkLeft", "blinkRight")[side]]["morphTargetBinds"] = [{"node": node, "index": 0, "weight": 1.0}]
    w.glb(DERIVED / "vrm1_robot_face.vrm")


def _look_targets(ball: Mesh, facing: float) -> list[tuple[str, np.ndarray]]:
    """Morph targets that turn an eyeball (local, file axes) up, down, to the avatar's left / right."""
    flip = np.diag([facing, 1.0, facing])
    head = ball.positions @ flip.T  # file axes -> head frame (its own inverse)
    out = []
    turns = (("up", 0, LOOK_DEG), ("down", 0, -LOOK_DEG), ("left", LOOK_DEG, 0), ("right", -LOOK_DEG, 0))
    for name, yaw, pitch in turns:
        out.append((name, (_turned(head, yaw, -pitch) - head) @ flip.T))
    return out


def example_vrm1_gltf() -> None:
    w = Writer(ASSETS / "vrm1_example.vrm")
    ext = w.doc["extensions"]["VRMC_vrm"]
    bones = ext["humanoid"]["humanBones"]
    eyes = (bones["leftEye"]["node"], bones["rightEye"]["node"])
    head = bones["head"]["node"]
    face = Face(w, eyes, 1.0)
    skin = w.material("skin")
    inv = np.linalg.inv(w.world[head])
    sphere = next(i for i, n in enumerate(w.doc["nodes"]) if n.get("name") == "Sphere")
    w.doc["nodes"][sphere].update(scale=[0.36, 0.42, 0.34], translation=[0.0, 0.02, -0.085])  # the file's head
    preset = ext["expressions"]["preset"]
    for side in (0, 1):
        lid, target = face.lid(side)
        mesh = w.mesh(f"Lid_{'LR'[side]}", lid.transformed(inv), [("close", target @ inv[:3, :3].T)], skin)
        node = w.node(f"Lid_{'LR'[side]}", head, mesh=mesh)
        preset.setdefault(("blinkLeft", "blinkRight")[side], {})["morphTargetBinds"] = [
            {"node": node, "index": 0, "weight": 1.0}]
        ball = face.eyeball_at(side, local=True)
        to_eye = _rotation_only(np.linalg.inv(w.world[eyes[side]]))  # the eye bone's own axes
        targets = [(n, t @ to_eye[:3, :3].T) for n, t in _look_targets(ball, 1.0)]
        eye_node = w.node(f"Eyeball_{'LR'[side]}", eyes[side], mesh=w.mesh(
            f"Eyeball_{'LR'[side]}", ball.transformed(to_eye), targets, skin))
        for k, name in enumerate(("lookUp", "lookDown", "lookLeft", "lookRight")):
            preset.setdefault(name, {}).setdefault("morphTargetBinds", []).append(
                {"node": eye_node, "index": k, "weight": 1.0})
    look = ext["lookAt"]
    look["type"] = "expression"
    for key in ("rangeMapHorizontalInner", "rangeMapHorizontalOuter", "rangeMapVerticalDown", "rangeMapVerticalUp"):
        look[key] = {"inputMaxValue": LOOK_DEG, "outputScale": 1.0}
    w.gltf(DERIVED / "vrm1_example_face.gltf")


def arkit_glb() -> None:
    """Plain glTF: the Suzanne file's skeleton stripped of its VRM extension, one face mesh with
    ARKit's eye targets, eye nodes named LeftEye / RightEye (empty: they only mark the centres)."""
    w = Writer(ASSETS / "vrm0_suzanne.vrm")
    ext = w.doc.pop("extensions")["VRM"]
    w.doc["extensionsUsed"] = [e for e in w.doc.get("extensionsUsed", []) if e != "VRM"]
    eyes = (_vrm0_bone(ext, "leftEye"), _vrm0_bone(ext, "rightEye"))
    for n in w.doc["nodes"]:
        if n.get("name") == "Suzanne":
            n.update(scale=[0.06, 0.06, 0.06], translation=[0.0, 0.23, 0.0], name="Hat")
    # glTF faces +z: turn the skeleton's root round (its eye bones sit on its -z-facing face)
    root = w.doc["scenes"][w.doc.get("scene", 0)]["nodes"][0]
    w.doc["nodes"][root]["rotation"] = [0.0, 1.0, 0.0, 0.0]
    w.recompute_world()
    w.doc["nodes"][eyes[0]]["name"], w.doc["nodes"][eyes[1]]["name"] = "LeftEye", "RightEye"
    face = Face(w, eyes, 1.0)
    lids = [face.lid(s) for s in (0, 1)]
    balls = [face.eyeball_at(s, local=False) for s in (0, 1)]
    parts = [face.skin_mesh(), lids[0][0], lids[1][0], balls[0], balls[1]]
    counts = [len(p.positions) for p in parts]
    starts = np.cumsum([0, *counts])
    n = starts[-1]
    targets: list[tuple[str, np.ndarray]] = []
    for side, name in ((0, "eyeBlinkLeft"), (1, "eyeBlinkRight")):
        t = np.zeros((n, 3))
        t[starts[1 + side]:starts[2 + side]] = lids[side][1]
        targets.append((name, t))
    for side, suffix in ((0, "Left"), (1, "Right")):
        ball = face.eyeball_at(side, local=True)
        look = dict(_look_targets(ball, 1.0))
        out_dir, in_dir = ("left", "right") if side == 0 else ("right", "left")
        for arkit, d in (("Up", "up"), ("Down", "down"), ("Out", out_dir), ("In", in_dir)):
            t = np.zeros((n, 3))
            t[starts[3 + side]:starts[4 + side]] = look[d]
            targets.append((f"eyeLook{arkit}{suffix}", t))
    w.node("Face", None, mesh=w.mesh("Face", merge(parts), targets, w.material("skin")))
    w.glb(DERIVED / "arkit_face.glb")


def main() -> None:
    DERIVED.mkdir(exist_ok=True)
    for make in (suzanne_vrm0, materials_vrm0, robot_vrm1, example_vrm1_gltf, arkit_glb):
        make()
    for p in sorted(DERIVED.iterdir()):
        print(f"{p.relative_to(ASSETS)} {p.stat().st_size} bytes")


if __name__ == "__main__":
    main()
