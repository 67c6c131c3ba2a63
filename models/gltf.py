"""Avatars as glTF 2.0: write the default avatar as `.glb`, read bring-your-own avatars.

Read by content (models.gltf_document): `.glb`, `.vrm`, `.gltf` with external buffers. What the
face is — eyes, blinks, lookAt — comes from VRM 0.x / VRM 1.0 / ARKit names (models.vrm). The
whole scene becomes one head mesh in our head frame, at rest, every vertex skinned (up to four
joints: a glTF skin's, or the node a plain mesh hangs under) to one palette of the file's
skeleton (models.skeleton), so that any joint posed later — the eye bones, a head — moves on
the GPU what it moves in the file; every node's own morph bindings are baked into our slots,
base colours are sampled per vertex.

Our own convention (the default avatar): it faces +z, eye nodes `LeftEye` / `RightEye` with an
eyeball mesh of material `gazelink_procedural_eye` under each, centred on the node, its +z the
line of sight; blink morph targets `Blink_L` / `Blink_R` named in `mesh.extras.targetNames`.

Inside gazelink the lids keep the paper's form — closed keyframe I plus W = open − closed — so a
file's rest pose (open) with blink target T becomes I = rest + T, W = −T.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, cast

import cv2
import numpy as np
import pygltflib

from gazelink.errors import UserError
from gazelink.models.avatar import AvatarModel, EyeSpec
from gazelink.models.geometry import MORPH_SLOTS, Mesh, Surface, merge, smooth_normals
from gazelink.models.gltf_document import DocumentError, GltfDocument
from gazelink.models.skeleton import Skeleton, Skin, blend
from gazelink.models.vrm import (ALL_SLOTS, BLINK_NAMES, BOTH, LEFT_EYE_NAMES, LID_SLOTS, RIGHT_EYE_NAMES,
                                 FaceError, FaceSpec, read_face)

__all__ = ["AvatarError", "avatar_to_glb", "load_avatar", "load_default_avatar", "default_avatar_path",
           "LEFT_EYE_NAMES", "RIGHT_EYE_NAMES", "BLINK_NAMES"]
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
        acc = pygltflib.Accessor(bufferView=len(self.views) - 1,
                                 componentType=_UINT if data.dtype == np.uint32 else _FLOAT,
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

class _Builder:
    """Turns a document and its face into our meshes, in the head frame, each vertex skinned to
    one palette (models.skeleton): a skin's joints, or the node a plain mesh hangs under."""

    def __init__(self, d: GltfDocument, face: FaceSpec, to_head: np.ndarray, slots: int) -> None:
        self.d, self.face, self.to_head, self.slots = d, face, to_head, slots
        self.world = d.world_matrices()
        self.eye_sets = [d.descendants(n) if n is not None else set() for n in face.eye_nodes]
        # a per-eye blink wins over the both-eye one for that eye
        self.lid_slots = {s for s in (0, 1) if any(b.slot == s for b in face.binds)}
        self.materials = _Materials(d)
        self.skeleton = self._skeleton()

    def _skeleton(self) -> Skeleton:
        """Every node of the file in the head frame, and the palette: each joint of each skin
        a mesh node in the scene uses (with its inverse bind matrix), then each mesh node
        itself (identity: what a plain mesh, or a vertex no joint weighs, follows)."""
        d = self.d
        self._entries: dict[tuple[str, int, int], int] = {}
        nodes: list[int] = []
        ibms: list[np.ndarray] = []
        for i in sorted(self.world):
            n = d.nodes[i]
            if n.get("mesh") is None:
                continue
            if n.get("skin") is not None and ("skin", n["skin"], 0) not in self._entries:
                skin = d.item("skins", n["skin"], f"node {i}")
                what = f"skin {n['skin']}"
                joints = skin.get("joints", [])
                if not isinstance(joints, list) or not joints:
                    raise DocumentError(f"{what} has no joints")
                for j in joints:
                    if j not in self.world:
                        raise DocumentError(f"{what} joint {j} is not in the scene")
                if skin.get("inverseBindMatrices") is not None:
                    ibm = d.accessor(skin["inverseBindMatrices"], what).reshape(-1, 4, 4).transpose(0, 2, 1)
                    if len(ibm) < len(joints):
                        raise DocumentError(f"{what} has fewer inverse bind matrices than joints")
                else:
                    ibm = np.broadcast_to(np.eye(4), (len(joints), 4, 4))
                for k, j in enumerate(joints):
                    self._entries[("skin", n["skin"], k)] = len(nodes)
                    nodes.append(j)
                    ibms.append(ibm[k])
            self._entries[("node", i, 0)] = len(nodes)
            nodes.append(i)
            ibms.append(np.eye(4))
        parents = np.full(len(d.nodes), -1)
        for i, n in enumerate(d.nodes):
            for c in n.get("children", []):
                parents[c] = i
        rest = np.stack([self.to_head @ self.world.get(i, np.eye(4)) for i in range(len(d.nodes))]) \
            if d.nodes else np.zeros((0, 4, 4))
        skeleton = Skeleton(parents, rest, np.asarray(nodes, np.int64), np.asarray(ibms, np.float64).reshape(-1, 4, 4),
                            tuple(str(n.get("name", "")) for n in d.nodes))
        self.palette = skeleton.rest_palette
        return skeleton

    def vertex_skin(self, node: int, prim: dict, count: int) -> tuple[np.ndarray, np.ndarray, Skin]:
        """(n, 4, 4) rest-pose matrices mesh -> head frame (skinned: blended joint matrices),
        (n, 2) how much each vertex follows the left / right eye joint, and the vertices' skin."""
        n = self.d.nodes[node]
        own = self._entries[("node", node, 0)]
        joints = np.full((count, 4), own, np.int32)
        weights = np.zeros((count, 4), np.float32)
        weights[:, 0] = 1.0
        if n.get("skin") is not None:
            a = prim["attributes"]
            what = f"skin {n['skin']}"
            if a.get("JOINTS_0") is None or a.get("WEIGHTS_0") is None:
                raise DocumentError(f"node {node} is skinned but a primitive has no JOINTS_0/WEIGHTS_0")
            jidx = self.d.accessor(a["JOINTS_0"], what).astype(np.int64)
            w = self.d.accessor(a["WEIGHTS_0"], what).astype(np.float64)
            count_joints = len(self.d.doc["skins"][n["skin"]]["joints"])
            if len(jidx) != count or len(w) != count or jidx.shape[1] != 4 or w.shape[1] != 4 \
                    or jidx.max() >= count_joints or jidx.min() < 0:
                raise DocumentError(f"node {node}: JOINTS_0 names a joint past the {count_joints} of {what}")
            w = np.maximum(w, 0.0)
            total = w.sum(axis=1, keepdims=True)
            weighed = total[:, 0] > 1e-9  # a vertex no joint weighs stays where its node puts it
            first = self._entries[("skin", n["skin"], 0)]
            joints[weighed] = (first + jidx[weighed]).astype(np.int32)
            weights[weighed] = (w[weighed] / total[weighed]).astype(np.float32)
        skin = Skin(joints, weights, self.palette)
        member = np.array([[int(j) in self.eye_sets[side] for side in (0, 1)] for j in self.skeleton.palette_nodes])
        eyes = np.einsum("nk,nks->ns", weights.astype(np.float64), member[joints].astype(np.float64))
        return blend(skin, self.palette), eyes, skin

    def per_vertex(self, attributes: dict, name: str, count: int, what: str) -> np.ndarray:
        """A morph target's attribute: one row per vertex of its primitive."""
        out = self.d.accessor(attributes[name], what)
        if len(out) != count:
            raise DocumentError(f"{what}: target {name} (accessor {attributes[name]}) has {len(out)} entries "
                                f"for {count} vertices")
        return out

    def part(self, node: int) -> list[Mesh]:
        d = self.d
        mesh_index = d.nodes[node]["mesh"]
        mesh = d.item("meshes", mesh_index, f"node {node}")
        binds = [b for b in self.face.binds if b.node == node]
        out = []
        for k, prim in enumerate(mesh.get("primitives", [])):
            if prim.get("mode", 4) != 4:
                continue  # triangles only
            what = f"mesh {mesh_index} primitive {k}"
            a = prim.get("attributes", {})
            if a.get("POSITION") is None:
                raise DocumentError(f"{what} has no POSITION")
            pos = d.accessor(a["POSITION"], what)
            if prim.get("indices") is not None:
                idx = d.accessor(prim["indices"], what).reshape(-1)
            else:
                idx = np.arange(len(pos))
            if idx.size % 3 or idx.size == 0 or idx.max() >= len(pos) or idx.min() < 0:
                raise DocumentError(f"{what} has triangle indices past its {len(pos)} vertices")
            nrm = d.accessor(a["NORMAL"], what) if a.get("NORMAL") is not None else smooth_normals(pos, idx)
            if len(nrm) != len(pos):
                raise DocumentError(f"{what}: NORMAL (accessor {a['NORMAL']}) has {len(nrm)} entries "
                                    f"for {len(pos)} vertices")
            color, uvs, surface = self.materials.surface(prim, a, len(pos), what)
            m, eyes, skin = self.vertex_skin(node, prim, len(pos))
            lin = m[:, :3, :3]
            rest = np.einsum("nij,nj->ni", lin, pos) + m[:, :3, 3]
            rest_n = np.einsum("nij,nj->ni", lin, nrm)
            deltas = np.zeros((self.slots, len(pos), 3))
            ndeltas = np.zeros((self.slots, len(pos), 3))
            targets = prim.get("targets", [])
            for b in binds:
                if b.target >= len(targets) or b.slot >= self.slots:
                    continue  # a primitive with fewer targets; gaze slots of a bone-lookAt file
                t = targets[b.target]
                dp = np.einsum("nij,nj->ni", lin, self.per_vertex(t, "POSITION", len(pos), what)) * b.weight \
                    if t.get("POSITION") is not None else np.zeros_like(rest)
                dn = np.einsum("nij,nj->ni", lin, self.per_vertex(t, "NORMAL", len(pos), what)) * b.weight \
                    if t.get("NORMAL") is not None else np.zeros_like(rest)
                if b.slot in (0, 1, BOTH):
                    sides = [b.slot] if b.slot != BOTH else [s for s in (0, 1) if s not in self.lid_slots]
                    for s in sides:
                        mask = np.ones(len(pos)) if b.slot != BOTH else (
                            (rest[:, 0] >= 0) if s == 0 else (rest[:, 0] < 0)).astype(float)
                        # the lid keyframes: closed I = rest + T, open = I + W with W = -T
                        deltas[s] -= dp * mask[:, None]
                        ndeltas[s] -= dn * mask[:, None]
                else:
                    deltas[b.slot] += dp
                    ndeltas[b.slot] += dn
            closed = rest - deltas[:LID_SLOTS].sum(axis=0)
            nclosed = rest_n - ndeltas[:LID_SLOTS].sum(axis=0)
            nclosed /= np.linalg.norm(nclosed, axis=1, keepdims=True) + 1e-12
            tris = idx.reshape(-1, 3)
            out.append(Mesh.build(closed, nclosed, color, tris, deltas, ndeltas, eye_weights=eyes, uvs=uvs,
                                  surfaces=(Surface(0, len(tris), *_material_fields(surface)),), skin=skin))
        return out


class _Materials:
    """A primitive's material as we draw it: vertex colour (COLOR_0 × baseColorFactor), the
    base-colour texture and its coordinates, alpha mode, and shading — MToon (VRM 1.0
    `VRMC_materials_mtoon`, VRM 0.x `materialProperties` of shader VRM/MToon) as a toon ramp,
    `KHR_materials_unlit` unlit, anything else lit."""

    def __init__(self, d: GltfDocument) -> None:
        self.d = d
        self._images: dict[int, np.ndarray | None] = {}
        vrm0 = (d.doc.get("extensions") or {}).get("VRM", {})
        self._vrm0 = {m.get("name"): m for m in vrm0.get("materialProperties", []) if m.get("shader") == "VRM/MToon"}

    def image(self, texture: Any, what: str) -> np.ndarray | None:
        tex = self.d.item("textures", texture, what)
        source = tex.get("source")
        if source is None:
            return None
        if source not in self._images:
            raw = np.frombuffer(self.d.image_bytes(source, f"texture {texture}"), np.uint8)
            img = cv2.imdecode(raw, cv2.IMREAD_UNCHANGED) if raw.size else None
            if img is None:
                raise DocumentError(f"image {source} is not a PNG or JPEG gazelink can decode")
            if img.dtype != np.uint8:
                if img.dtype.kind not in "ui":
                    raise DocumentError(f"image {source} has {img.dtype} pixels, not integer ones")
                top = np.iinfo(cast("np.dtype[np.integer[Any]]", img.dtype)).max  # an integer type, checked above
                img = (img / top * 255).astype(np.uint8)
            channels = img.ndim if img.ndim == 2 else img.shape[2]
            code = {2: cv2.COLOR_GRAY2RGBA, 3: cv2.COLOR_BGR2RGBA, 4: cv2.COLOR_BGRA2RGBA}[channels]
            self._images[source] = cv2.cvtColor(img, code)
        return self._images[source]

    def surface(self, prim: dict[str, Any], a: dict[str, Any], count: int, what: str
                ) -> tuple[np.ndarray, np.ndarray | None, Surface]:
        """(vertex colours, uvs or None, the surface for the primitive's triangles)."""
        if a.get("COLOR_0") is not None:
            color = self.d.accessor(a["COLOR_0"], what)[:, :3].copy()
        else:
            color = np.ones((count, 3))
        if prim.get("material") is None:
            return color * 0.8, None, Surface(0, 0)
        mat = self.d.item("materials", prim["material"], what)
        pbr = mat.get("pbrMetallicRoughness", {})
        factor = pbr.get("baseColorFactor", [1.0, 1.0, 1.0, 1.0])
        color *= np.asarray(factor[:3])
        tex = pbr.get("baseColorTexture")
        props = self._vrm0.get(mat.get("name"), {})
        if tex is None and "_MainTex" in props.get("textureProperties", {}):
            tex = {"index": props["textureProperties"]["_MainTex"]}
        image, uvs = None, None
        if tex is not None and a.get(f"TEXCOORD_{tex.get('texCoord', 0)}") is not None:
            image = self.image(tex.get("index"), f"material {prim['material']}")
            uvs = self.d.accessor(a[f"TEXCOORD_{tex.get('texCoord', 0)}"], what)[:, :2] if image is not None else None
        ext = mat.get("extensions") or {}
        shading, shade, shift, toony = "lit", (0.6, 0.6, 0.6), 0.0, 0.9
        if "VRMC_materials_mtoon" in ext:
            m = ext["VRMC_materials_mtoon"]
            shading, shade = "toon", tuple(m.get("shadeColorFactor", [1.0, 1.0, 1.0])[:3])
            shift, toony = float(m.get("shadingShiftFactor", 0.0)), float(m.get("shadingToonyFactor", 0.9))
        elif props:
            vec, flt = props.get("vectorProperties", {}), props.get("floatProperties", {})
            shading, shade = "toon", tuple(vec.get("_ShadeColor", [0.97, 0.81, 0.86, 1.0])[:3])
            shift, toony = float(flt.get("_ShadeShift", 0.0)), float(flt.get("_ShadeToony", 0.9))
        elif "KHR_materials_unlit" in ext:
            shading = "unlit"
        mode = mat.get("alphaMode", "OPAQUE")
        if mode not in ("OPAQUE", "MASK", "BLEND"):
            raise DocumentError(f"material {prim['material']} has alphaMode {mode!r}")
        return color, uvs, Surface(0, 0, image, float(factor[3]) if len(factor) > 3 else 1.0, mode,
                                   float(mat.get("alphaCutoff", 0.5)), shading, shade, shift, toony,
                                   bool(mat.get("doubleSided", False)))


def _material_fields(surface: Surface) -> tuple[Any, ...]:
    """A surface's material fields (all but its triangle range)."""
    return tuple(getattr(surface, f.name) for f in dataclasses.fields(surface))[2:]


def _read(p: Path) -> tuple[GltfDocument, FaceSpec]:
    try:
        d = GltfDocument(p)
        return d, read_face(d.doc)
    except (DocumentError, FaceError) as exc:
        raise AvatarError(f"{p}: {exc}") from None
    except OSError as exc:
        raise AvatarError(f"{p}: cannot read ({exc.strerror or exc})") from None


def _procedural_eye_nodes(d: GltfDocument, eye_sets: list[set[int]]) -> bool:
    names = [m.get("name") for m in d.doc.get("materials", [])]
    for i in set().union(*eye_sets):
        mesh = d.nodes[i].get("mesh")
        if mesh is not None:
            for prim in d.meshes[mesh].get("primitives", []):
                material = prim.get("material")
                if material is not None and material < len(names) and names[material] == EYE_MATERIAL:
                    return True
    return False


def _missing_eyes(face: FaceSpec) -> str:
    if face.source == "VRM 1.0":
        where = "VRMC_vrm humanoid {} bone"
    elif face.source == "VRM 0.x":
        where = "VRM humanoid {} bone"
    else:
        where = "{} node (one of " + ", ".join(LEFT_EYE_NAMES[:4]) + ", ...)"
    return "; ".join(where.format(side) for side, n in zip(("leftEye", "rightEye"), face.eye_nodes, strict=True)
                     if n is None)


def _blink_names(face: FaceSpec, side: int) -> str:
    return {"VRM 1.0": ("expression blinkLeft or blink", "expression blinkRight or blink"),
            "VRM 0.x": ("blend shape group blink_l or blink", "blend shape group blink_r or blink")}.get(
        face.source, (f"morph target {BLINK_NAMES[0][0]} or {BLINK_NAMES[0][1]}",
                      f"morph target {BLINK_NAMES[1][0]} or {BLINK_NAMES[1][1]}"))[side]


def _found_targets(d: GltfDocument) -> str:
    names = sorted({str(n) for m in d.meshes for n in (m.get("extras") or {}).get("targetNames", [])})
    return f" (morph targets found: {', '.join(names) or 'none named'})"


#: What malformed JSON in a brought file can still raise from deep in its reading where no check
#: names the field: the file's fault, so a one-line AvatarError naming the file, not a traceback.
_MALFORMED = (KeyError, IndexError, TypeError, ValueError, AttributeError, ArithmeticError)


def load_avatar(path: str | Path) -> AvatarModel:
    """A bring-your-own avatar (glb, vrm or gltf, by content): its meshes in our head frame
    (origin at the eye midpoint, facing +z). Raises AvatarError naming what is missing."""
    p = Path(path)
    try:
        model = _load_avatar(p)
    except AvatarError:
        raise
    except _MALFORMED as exc:
        raise AvatarError(f"{p}: not a usable avatar file ({type(exc).__name__}: {exc})") from None
    if not _finite(model):
        raise AvatarError(f"{p}: its posed geometry holds NaN or infinite values (a degenerate transform?)")
    return model


def _finite(value: object) -> bool:
    """Whether every float array and float in an avatar (dataclasses, tuples) is finite."""
    if isinstance(value, np.ndarray):
        return value.dtype.kind != "f" or bool(np.isfinite(value).all())
    if isinstance(value, float):
        return np.isfinite(value)
    if isinstance(value, (list, tuple)):
        return all(_finite(v) for v in value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return all(_finite(getattr(value, f.name)) for f in dataclasses.fields(value))
    return True


def _load_avatar(p: Path) -> AvatarModel:
    if not p.is_file():
        raise AvatarError(f"{p}: no such avatar file")
    d, face = _read(p)
    facing = np.diag([face.facing, 1.0, face.facing, 1.0])  # VRM 0.x faces -z: turn it about y
    looks = face.look_at.kind == "expression" and any(b.slot >= LID_SLOTS for b in face.binds)
    if None in face.eye_nodes and not looks:
        raise AvatarError(f"{p}: no eyes: missing the {_missing_eyes(face)}")
    try:
        world = d.world_matrices()
    except DocumentError as exc:
        raise AvatarError(f"{p}: {exc}") from None
    eye_nodes = [n for n in face.eye_nodes if n is not None]
    if any(n not in world for n in eye_nodes):
        raise AvatarError(f"{p}: the eye nodes are not in the scene")
    if len(eye_nodes) == 2:
        centres_world = np.array([world[n][:3, 3] for n in eye_nodes])
    else:
        try:
            centres_world = _eyes_from_looks(p, d, face, facing)
        except DocumentError as exc:
            raise AvatarError(f"{p}: {exc}") from None
    to_head = facing.copy()
    to_head[:3, 3] = -(facing[:3, :3] @ centres_world.mean(axis=0))
    centres = centres_world @ facing[:3, :3].T + to_head[:3, 3]
    eye_sets = [d.descendants(n) for n in eye_nodes]
    procedural = _procedural_eye_nodes(d, eye_sets)
    slots = ALL_SLOTS if face.look_at.kind == "expression" and not procedural else LID_SLOTS
    try:
        b = _Builder(d, face, to_head, slots)
        if procedural:
            return _with_procedural_eyes(p, b, eye_nodes, centres)
        parts = [m for i in sorted(b.world) if d.nodes[i].get("mesh") is not None for m in b.part(i)]
    except DocumentError as exc:
        raise AvatarError(f"{p}: {exc}") from None
    if not parts:
        raise AvatarError(f"{p}: no triangle meshes in the scene")
    head = merge(parts)
    for side in (0, 1):
        if not head.has_morph(side):
            raise AvatarError(f"{p}: no blink for the {('left', 'right')[side]} eye: "
                              f"{_blink_names(face, side)} moves no vertex{_found_targets(d)}")
    assert head.eye_weights is not None
    radius = EyeSpec().radius
    if face.look_at.kind == "bone":
        for side, name in ((0, "leftEye"), (1, "rightEye")):
            if not np.any(head.eye_weights[:, side] > 0):
                raise AvatarError(f"{p}: the {name} bone moves no geometry (no vertex is skinned to it "
                                  "and no mesh hangs under it), and the lookAt type is bone")
        near = [np.linalg.norm(head.positions[head.eye_weights[:, s] > 0.5] - centres[s], axis=1) for s in (0, 1)]
        radius = float(np.median(np.concatenate(near))) if sum(len(n) for n in near) else radius
    elif not np.any(head.deltas[LID_SLOTS:]):
        raise AvatarError(f"{p}: the lookAt type is expression, but no lookUp/lookDown/lookLeft/lookRight "
                          "expression moves a vertex")
    half_ipd = float(np.linalg.norm(centres[0] - centres[1]) / 2)
    _check_size(p, radius, half_ipd)
    notes: tuple[str, ...] = () if len(eye_nodes) == 2 else (
        "no eye bones: each eye's centre is where the look expressions move the face",)
    empty = Mesh.build(np.zeros((0, 3)), np.zeros((0, 3)), (1, 1, 1), np.zeros((0, 3)))
    return AvatarModel(head=head, eyeball_left=empty, eyeball_right=empty, eye_centres=centres,
                       eye=EyeSpec(radius=radius, half_ipd=half_ipd), name=p.stem, look_at=face.look_at,
                       source=face.source, facing=face.facing, notes=face.notes + notes, skeleton=b.skeleton,
                       eye_joints=(eye_nodes[0], eye_nodes[1]) if len(eye_nodes) == 2 else None)


def _eyes_from_looks(p: Path, d: GltfDocument, face: FaceSpec, facing: np.ndarray) -> np.ndarray:
    """Where the eyes are in a file without eye bones whose eyes turn by expressions (eyes drawn
    on the face, VRM 0.x BlendShape lookAt): the middle of the vertices the look expressions
    move, on each side of the face; in the file's frame."""
    b = _Builder(d, face, facing, ALL_SLOTS)
    parts = [m for i in sorted(b.world) if d.nodes[i].get("mesh") is not None for m in b.part(i)]
    if not parts:
        raise AvatarError(f"{p}: no triangle meshes in the scene")
    head = merge(parts)
    moved = np.abs(head.deltas[LID_SLOTS:]).max(axis=(0, 2)) > 0
    points = head.positions[moved]
    middle = float(np.median(points[:, 0])) if len(points) else 0.0
    sides = [points[points[:, 0] > middle], points[points[:, 0] < middle]]  # +x: the avatar's left
    if min(len(s) for s in sides) < 3:
        raise AvatarError(f"{p}: no eyes: no eye bones, and the look expressions do not move two eyes "
                          f"({_missing_eyes(face)})")
    centres = np.array([s.mean(axis=0) for s in sides])
    return centres @ facing[:3, :3].T  # facing is its own inverse: back to the file's frame


def _check_size(p: Path, radius: float, half_ipd: float) -> None:
    if not (0.003 < radius < 0.05 and 0.01 < half_ipd < 0.1) or not math.isfinite(radius):
        raise AvatarError(f"{p}: eyes of radius {radius:.4f} m, {2 * half_ipd:.4f} m apart are not human-sized "
                          "(the avatar must be in metres)")


def _with_procedural_eyes(p: Path, b: _Builder, eye_nodes: list[int], centres: np.ndarray) -> AvatarModel:
    """Our own convention (the default avatar): an eyeball mesh under each eye node, shaded
    procedurally, turned as a whole; everything else is the head."""
    d = b.d
    eye_parts = set().union(*b.eye_sets)
    eyeballs = []
    for side in range(len(eye_nodes)):
        nodes = [i for i in sorted(b.eye_sets[side]) if d.nodes[i].get("mesh") is not None]
        local = np.eye(4)
        local[:3, 3] = -centres[side]
        meshes = [m.transformed(local) for i in nodes for m in b.part(i)]
        if not meshes:
            raise AvatarError(f"{p}: the {('left', 'right')[side]} eye has no triangle primitives")
        eyeballs.append(merge([Mesh.build(m.positions, m.normals, m.colors, m.indices) for m in meshes]))
    head_parts = [m for i in sorted(b.world) if d.nodes[i].get("mesh") is not None and i not in eye_parts
                  for m in b.part(i)]
    if not head_parts:
        raise AvatarError(f"{p}: no head mesh besides the eyes")
    head = merge(head_parts)
    head = Mesh.build(head.positions, head.normals, head.colors, head.indices, head.deltas, head.normal_deltas)
    for side in (0, 1):
        if not head.has_morph(side):
            raise AvatarError(f"{p}: no blink for the {('left', 'right')[side]} eye: "
                              f"{_blink_names(b.face, side)} moves no vertex{_found_targets(d)}")
    radius = float(np.median(np.linalg.norm(eyeballs[0].positions, axis=1)))
    half_ipd = float(np.linalg.norm(centres[0] - centres[1]) / 2)
    eye = EyeSpec(radius=radius, half_ipd=half_ipd)
    for mat in d.doc.get("materials", []):
        if mat.get("name") == EYE_MATERIAL and mat.get("extras"):
            eye = EyeSpec(radius=radius, half_ipd=half_ipd,
                          iris_angle_deg=float(mat["extras"].get("iris_angle_deg", eye.iris_angle_deg)),
                          pupil_angle_deg=float(mat["extras"].get("pupil_angle_deg", eye.pupil_angle_deg)))
    _check_size(p, radius, half_ipd)
    return AvatarModel(head=head, eyeball_left=eyeballs[0], eyeball_right=eyeballs[1],
                       eye_centres=centres, eye=eye, name=p.stem, source=b.face.source)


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
