"""Avatars as glTF 2.0: write the default avatar as `.glb`, read bring-your-own avatars.

Convention (the default avatar follows it; others are read by the common names):
- the avatar faces +z with +y up (glTF / VRM 1.0);
- eye nodes `LeftEye` / `RightEye` (also `Eye_L`/`Eye_R`, `leftEye`/`rightEye`,
  `J_Adj_L_FaceEye`/`J_Adj_R_FaceEye`); the mesh under each eye node is that eyeball, centred on
  the node, its +z the line of sight;
- blink morph targets `Blink_L` / `Blink_R` (also ARKit `eyeBlinkLeft` / `eyeBlinkRight`, and
  `EyeBlink_L`, `blink_l`, …), named in `mesh.extras.targetNames`; weight 1 closes that eye.

Inside gazelink the lids keep the paper's form — closed keyframe I plus W = open − closed — so a
file's rest pose (open) with blink target T becomes I = rest + T, W = −T.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pygltflib

from gazelink.errors import UserError
from gazelink.models.avatar import AvatarModel, EyeSpec
from gazelink.models.geometry import MORPH_SLOTS, Mesh, merge

LEFT_EYE_NAMES = ("LeftEye", "Eye_L", "eye_L", "leftEye", "Left_Eye", "J_Adj_L_FaceEye")
RIGHT_EYE_NAMES = ("RightEye", "Eye_R", "eye_R", "rightEye", "Right_Eye", "J_Adj_R_FaceEye")
BLINK_NAMES = (
    ("Blink_L", "eyeBlinkLeft", "EyeBlink_L", "EyeBlinkLeft", "blink_l", "Blink_Left", "eyeBlink_L"),
    ("Blink_R", "eyeBlinkRight", "EyeBlink_R", "EyeBlinkRight", "blink_r", "Blink_Right", "eyeBlink_R"),
)
EYE_MATERIAL = "gazelink_procedural_eye"
_FLOAT, _UINT = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_BUFFER = 34962, 34963


class AvatarError(UserError, ValueError):
    pass


# ---------------------------------------------------------------- writing

class _Packer:
    """Accumulates binary data, buffer views and accessors (4-byte aligned)."""

    def __init__(self) -> None:
        self.blob = bytearray()
        self.views: list[pygltflib.BufferView] = []
        self.accessors: list[pygltflib.Accessor] = []

    def add(self, array: np.ndarray, kind: str, target: int | None, minmax: bool = False) -> int:
        data = np.ascontiguousarray(array)
        while len(self.blob) % 4:
            self.blob.append(0)
        self.views.append(pygltflib.BufferView(buffer=0, byteOffset=len(self.blob), byteLength=data.nbytes,
                                               target=target))
        self.blob += data.tobytes()
        acc = pygltflib.Accessor(bufferView=len(self.views) - 1, componentType=_UINT if data.dtype == np.uint32 else _FLOAT,
                                 count=len(data), type=kind)
        if minmax:
            acc.min = [float(v) for v in data.min(axis=0)]
            acc.max = [float(v) for v in data.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _rest_pose(mesh: Mesh) -> tuple[np.ndarray, np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """(positions, normals, blink targets) with both eyes open at rest."""
    pos = mesh.positions + mesh.deltas.sum(axis=0)
    nrm = mesh.normals + mesh.normal_deltas.sum(axis=0)
    nrm = nrm / (np.linalg.norm(nrm, axis=1, keepdims=True) + 1e-12)
    targets = [(-mesh.deltas[k], -mesh.normal_deltas[k]) for k in range(MORPH_SLOTS)]
    return pos.astype(np.float32), nrm.astype(np.float32), targets


def avatar_to_glb(model: AvatarModel) -> bytes:
    """The avatar as glTF 2.0 binary; deterministic for the same model."""
    pk = _Packer()
    pos, nrm, targets = _rest_pose(model.head)
    head_prim = pygltflib.Primitive(
        attributes=pygltflib.Attributes(POSITION=pk.add(pos, "VEC3", _ARRAY_BUFFER, True),
                                        NORMAL=pk.add(nrm, "VEC3", _ARRAY_BUFFER),
                                        COLOR_0=pk.add(model.head.colors, "VEC3", _ARRAY_BUFFER)),
        indices=pk.add(model.head.indices.reshape(-1).astype(np.uint32), "SCALAR", _ELEMENT_BUFFER),
        targets=[{"POSITION": pk.add(t.astype(np.float32), "VEC3", _ARRAY_BUFFER, True),
                  "NORMAL": pk.add(n.astype(np.float32), "VEC3", _ARRAY_BUFFER)} for t, n in targets],
        material=0)
    eye_prims = []
    for eyeball in (model.eyeball_left, model.eyeball_right):
        eye_prims.append(pygltflib.Primitive(
            attributes=pygltflib.Attributes(POSITION=pk.add(eyeball.positions, "VEC3", _ARRAY_BUFFER, True),
                                            NORMAL=pk.add(eyeball.normals, "VEC3", _ARRAY_BUFFER)),
            indices=pk.add(eyeball.indices.reshape(-1).astype(np.uint32), "SCALAR", _ELEMENT_BUFFER),
            material=1))
    meshes = [pygltflib.Mesh(name="Head", primitives=[head_prim], weights=[0.0, 0.0],
                             extras={"targetNames": ["Blink_L", "Blink_R"]}),
              pygltflib.Mesh(name="EyeballLeft", primitives=[eye_prims[0]]),
              pygltflib.Mesh(name="EyeballRight", primitives=[eye_prims[1]])]
    left, right = (list(map(float, c)) for c in model.eye_centres)
    nodes = [pygltflib.Node(name="Avatar", children=[1, 2, 3]),
             pygltflib.Node(name="Head", mesh=0),
             pygltflib.Node(name="LeftEye", mesh=1, translation=left),
             pygltflib.Node(name="RightEye", mesh=2, translation=right)]
    materials = [pygltflib.Material(name="skin_vertex_colours", doubleSided=True,
                                    pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(metallicFactor=0.0,
                                                                                        roughnessFactor=0.8)),
                 pygltflib.Material(name=EYE_MATERIAL,
                                    extras={"iris_angle_deg": model.eye.iris_angle_deg,
                                            "pupil_angle_deg": model.eye.pupil_angle_deg})]
    gltf = pygltflib.GLTF2(
        asset=pygltflib.Asset(version="2.0", generator="gazelink models.avatar"),
        scene=0, scenes=[pygltflib.Scene(nodes=[0])], nodes=nodes, meshes=meshes, materials=materials,
        accessors=pk.accessors, bufferViews=pk.views, buffers=[pygltflib.Buffer(byteLength=len(pk.blob))])
    gltf.set_binary_blob(bytes(pk.blob))
    return b"".join(gltf.save_to_bytes())


# ---------------------------------------------------------------- reading

def _node_matrix(node: pygltflib.Node) -> np.ndarray:
    if node.matrix:
        return np.asarray(node.matrix, np.float64).reshape(4, 4).T  # glTF is column-major
    t = np.eye(4)
    if node.translation:
        t[:3, 3] = node.translation
    r = np.eye(4)
    if node.rotation:
        x, y, z, w = node.rotation
        r[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]]
    s = np.diag([*(node.scale or [1.0, 1.0, 1.0]), 1.0])
    return t @ r @ s


class _Reader:
    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.gltf = pygltflib.GLTF2().load(str(path))
        except Exception as exc:  # pygltflib raises whatever its parsers raise
            raise AvatarError(f"{path}: not a readable glTF 2.0 file ({type(exc).__name__}: {exc})") from None
        if self.gltf is None or not self.gltf.nodes:
            raise AvatarError(f"{path}: not a readable glTF 2.0 file (no nodes)")
        self.blob = self.gltf.binary_blob()

    def accessor(self, index: int) -> np.ndarray:
        g = self.gltf
        try:
            acc = g.accessors[index]
            view = g.bufferViews[acc.bufferView]
        except (IndexError, TypeError):
            raise AvatarError(f"{self.path}: accessor {index} is missing or has no data") from None
        if self.blob is None:
            raise AvatarError(f"{self.path}: external buffers are not supported; use a .glb")
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}.get(acc.type)
        dtype = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}.get(acc.componentType)
        if width is None or dtype is None:
            raise AvatarError(f"{self.path}: accessor {index} has an unsupported type")
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        itemsize = np.dtype(dtype).itemsize * width
        stride = view.byteStride or itemsize
        end = start + stride * (acc.count - 1) + itemsize
        if end > len(self.blob) or acc.count <= 0:
            raise AvatarError(f"{self.path}: accessor {index} runs past the end of the buffer")
        raw = np.frombuffer(self.blob, np.uint8, end - start, start)
        rows = np.lib.stride_tricks.as_strided(raw, (acc.count, itemsize), (stride, 1))
        out = np.ascontiguousarray(rows).view(dtype).reshape(acc.count, width)
        if acc.normalized and dtype != np.float32:
            out = out / np.iinfo(dtype).max
        return out.astype(np.float64 if dtype == np.float32 else np.int64)

    def world_matrices(self) -> dict[int, np.ndarray]:
        g = self.gltf
        roots = g.scenes[g.scene or 0].nodes if g.scenes else list(range(len(g.nodes)))
        out: dict[int, np.ndarray] = {}
        stack = [(i, np.eye(4)) for i in roots]
        while stack:
            i, parent = stack.pop()
            if i in out:
                continue
            out[i] = parent @ _node_matrix(g.nodes[i])
            stack += [(c, out[i]) for c in (g.nodes[i].children or [])]
        return out

    def find_node(self, names: tuple[str, ...]) -> int | None:
        for wanted in names:
            for i, n in enumerate(self.gltf.nodes):
                if n.name == wanted:
                    return i
        return None

    def descendants(self, index: int) -> list[int]:
        out, stack = [], [index]
        while stack:
            i = stack.pop()
            out.append(i)
            stack += self.gltf.nodes[i].children or []
        return out

    def mesh_of_node(self, node: int, matrix: np.ndarray) -> list[tuple[Mesh, list[str]]]:
        g = self.gltf
        mesh = g.meshes[g.nodes[node].mesh]
        names = list((mesh.extras or {}).get("targetNames", []))
        out = []
        for prim in mesh.primitives:
            if prim.mode not in (None, 4):
                continue  # triangles only
            a = prim.attributes
            if a.POSITION is None:
                raise AvatarError(f"{self.path}: mesh {mesh.name!r} has a primitive without POSITION")
            pos = self.accessor(a.POSITION)
            nrm = self.accessor(a.NORMAL) if a.NORMAL is not None else pos / (np.linalg.norm(pos, axis=1, keepdims=True) + 1e-12)
            if a.COLOR_0 is not None:
                color = self.accessor(a.COLOR_0)[:, :3]
            else:
                color = np.array([0.8, 0.8, 0.8])
                if prim.material is not None and g.materials[prim.material].pbrMetallicRoughness:
                    factor = g.materials[prim.material].pbrMetallicRoughness.baseColorFactor
                    color = np.asarray(factor[:3]) if factor else color
            idx = self.accessor(prim.indices).reshape(-1) if prim.indices is not None else np.arange(len(pos))
            if idx.size % 3 or idx.max() >= len(pos):
                raise AvatarError(f"{self.path}: mesh {mesh.name!r} has bad triangle indices")
            targets = [self.accessor(t["POSITION"]) if t.get("POSITION") is not None else np.zeros_like(pos)
                       for t in (prim.targets or [])]
            ntargets = [self.accessor(t["NORMAL"]) if t.get("NORMAL") is not None else np.zeros_like(pos)
                        for t in (prim.targets or [])]
            out.append((_with_targets(pos, nrm, color, idx, targets, ntargets, names, matrix), names))
        return out


def _with_targets(pos: np.ndarray, nrm: np.ndarray, color: np.ndarray, idx: np.ndarray,
                  targets: list[np.ndarray], ntargets: list[np.ndarray], names: list[str],
                  matrix: np.ndarray) -> Mesh:
    """Our Mesh (closed keyframe + open deltas per slot) from a rest pose and blink targets."""
    deltas = np.zeros((MORPH_SLOTS, *pos.shape))
    ndeltas = np.zeros((MORPH_SLOTS, *pos.shape))
    for slot, aliases in enumerate(BLINK_NAMES):
        for k, name in enumerate(names):
            if name in aliases and k < len(targets):
                deltas[slot] = -targets[k]
                ndeltas[slot] = -ntargets[k]
    closed = pos - deltas.sum(axis=0)
    nclosed = nrm - ndeltas.sum(axis=0)
    return Mesh.build(closed, nclosed, color, idx.reshape(-1, 3), deltas, ndeltas).transformed(matrix)


def load_avatar(path: str | Path) -> AvatarModel:
    """A bring-your-own avatar: its meshes in our head frame (origin at the eye midpoint)."""
    p = Path(path)
    if not p.exists():
        raise AvatarError(f"{p}: no such avatar file")
    r = _Reader(p)
    eye_nodes = [r.find_node(LEFT_EYE_NAMES), r.find_node(RIGHT_EYE_NAMES)]
    missing = [f"{side} eye node (one of {', '.join(names)})"
               for side, names, node in (("left", LEFT_EYE_NAMES, eye_nodes[0]), ("right", RIGHT_EYE_NAMES, eye_nodes[1]))
               if node is None]
    all_targets = sorted({n for m in (r.gltf.meshes or []) for n in (m.extras or {}).get("targetNames", [])})
    for side, aliases in zip(("left", "right"), BLINK_NAMES, strict=True):
        if not set(aliases) & set(all_targets):
            missing.append(f"{side} blink morph target (one of {', '.join(aliases[:3])}, ...)")
    if missing:
        found = ", ".join(all_targets) or "none"
        raise AvatarError(f"{p}: missing {'; '.join(missing)} (morph targets found: {found})")
    world = r.world_matrices()
    if eye_nodes[0] not in world or eye_nodes[1] not in world:
        raise AvatarError(f"{p}: the eye nodes are not in the scene")
    centres_world = np.array([world[n][:3, 3] for n in eye_nodes])  # type: ignore[index]
    origin = centres_world.mean(axis=0)
    to_head = np.eye(4)
    to_head[:3, 3] = -origin
    eye_parts: set[int] = set()
    eyeballs = []
    for n in eye_nodes:
        parts = [i for i in r.descendants(n) if r.gltf.nodes[i].mesh is not None]  # type: ignore[arg-type]
        if not parts:
            raise AvatarError(f"{p}: eye node {r.gltf.nodes[n].name!r} has no eyeball mesh")  # type: ignore[index]
        eye_parts |= set(parts)
        centre = world[n][:3, 3]  # type: ignore[index]
        local = np.eye(4)
        local[:3, 3] = -centre
        eyeballs.append(merge([m for i in parts for m, _ in r.mesh_of_node(i, local @ world[i])]))
    head_parts = [m for i in sorted(world) if r.gltf.nodes[i].mesh is not None and i not in eye_parts
                  for m, _ in r.mesh_of_node(i, to_head @ world[i])]
    if not head_parts:
        raise AvatarError(f"{p}: no head mesh besides the eyes")
    head = merge(head_parts)
    radius = float(np.median(np.linalg.norm(eyeballs[0].positions, axis=1)))
    half_ipd = float(np.linalg.norm(centres_world[0] - centres_world[1]) / 2)
    eye = EyeSpec(radius=radius, half_ipd=half_ipd)
    for mat in r.gltf.materials or []:
        if mat.name == EYE_MATERIAL and mat.extras:
            eye = EyeSpec(radius=radius, half_ipd=half_ipd,
                          iris_angle_deg=float(mat.extras.get("iris_angle_deg", eye.iris_angle_deg)),
                          pupil_angle_deg=float(mat.extras.get("pupil_angle_deg", eye.pupil_angle_deg)))
    if not (0.003 < radius < 0.05 and 0.01 < half_ipd < 0.1) or not math.isfinite(radius):
        raise AvatarError(f"{p}: eyes of radius {radius:.4f} m, {2 * half_ipd:.4f} m apart are not human-sized "
                          "(the avatar must be in metres)")
    return AvatarModel(head=head, eyeball_left=eyeballs[0], eyeball_right=eyeballs[1],
                       eye_centres=centres_world - origin, eye=eye, name=p.stem)


# ---------------------------------------------------------------- the shipped default

DEFAULT_AVATAR_FILE = "default_avatar.glb"


def default_avatar_path() -> Path:
    return Path(__file__).with_name(DEFAULT_AVATAR_FILE)


def load_default_avatar() -> AvatarModel:
    """The committed default avatar (models/default_avatar.glb, made by build_default_avatar)."""
    model = load_avatar(default_avatar_path())
    return AvatarModel(model.head, model.eyeball_left, model.eyeball_right, model.eye_centres,
                       model.eye, name="default")


def main(argv: list[str] | None = None) -> int:
    """Regenerate models/default_avatar.glb from the generator (run after changing models.avatar)."""
    from gazelink.models.avatar import build_default_avatar

    out = Path(argv[0]) if argv else default_avatar_path()
    out.write_bytes(avatar_to_glb(build_default_avatar()))
    print(f"wrote {out} ({out.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    import sys

    raise SystemExit(main(sys.argv[1:]))
