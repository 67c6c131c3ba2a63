"""A glTF 2.0 document read by its content, not its name: a binary container (magic `glTF`,
whatever the extension: `.glb`, `.vrm`) or JSON (`.gltf`) with its buffers in the container,
beside the file, or in `data:` URIs. Accessors come back as numpy arrays, sparse ones included.

Every index the document holds is checked where it is used; a bad one raises `DocumentError`
naming it (never an IndexError from deep inside).
"""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path
from typing import Any
from urllib.parse import unquote

import numpy as np

GLB_MAGIC = b"glTF"
_JSON_CHUNK, _BIN_CHUNK = 0x4E4F534A, 0x004E4942
#: keyed by what the JSON may hold, None included (a missing field)
_WIDTH: dict[str | None, int] = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_DTYPE: dict[int | None, type[np.integer[Any]] | type[np.float32]] = {
    5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
#: Extensions a file may *require* that we honour (or that change nothing we draw).
SUPPORTED_REQUIRED = frozenset({"KHR_materials_unlit", "VRM", "VRMC_vrm", "VRMC_materials_mtoon",
                                "VRMC_springBone", "VRMC_node_constraint"})


class DocumentError(ValueError):
    pass


def _glb(data: bytes) -> tuple[dict[str, Any], bytes | None]:
    if len(data) < 20:
        raise DocumentError("binary glTF shorter than its header")
    _, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise DocumentError(f"binary glTF version {version}, not 2")
    doc: dict[str, Any] | None = None
    blob = None
    at = 12
    end = min(length, len(data))
    while at + 8 <= end:
        size, kind = struct.unpack_from("<II", data, at)
        chunk = data[at + 8:at + 8 + size]
        if len(chunk) < size:
            raise DocumentError("binary glTF chunk runs past the end of the file")
        if kind == _JSON_CHUNK and doc is None:
            doc = _json(chunk)
        elif kind == _BIN_CHUNK and blob is None:
            blob = chunk
        at += 8 + size
    if doc is None:
        raise DocumentError("binary glTF without a JSON chunk")
    return doc, blob


def _json(data: bytes) -> dict[str, Any]:
    try:
        doc = json.loads(data.decode("utf-8-sig"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DocumentError(f"neither binary glTF nor glTF JSON ({type(exc).__name__}: {exc})") from None
    if not isinstance(doc, dict):
        raise DocumentError("glTF JSON is not an object")
    return doc


def _uri_bytes(uri: str, base: Path, what: str) -> bytes:
    if uri.startswith("data:"):
        head, _, payload = uri.partition(",")
        if not head.endswith(";base64"):
            raise DocumentError(f"{what}: only base64 data URIs are supported")
        return base64.b64decode(payload)
    if "://" in uri:
        raise DocumentError(f"{what}: {uri!r} is not a local file (nothing is downloaded)")
    path = base / unquote(uri)
    if not path.is_file():
        raise DocumentError(f"{what}: its file {path.name!r} is not beside the .gltf")
    return path.read_bytes()


def _natural(value: Any, what: str) -> int:
    """A non-negative JSON integer, or a DocumentError naming `what`."""
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise DocumentError(f"{what} is {value!r}, not a non-negative integer")
    return value


class GltfDocument:
    def __init__(self, path: Path) -> None:
        self.path = path
        data = path.read_bytes()
        if data[:4] == GLB_MAGIC:
            self.doc, blob = _glb(data)
        else:
            self.doc, blob = _json(data), None
        asset = self.doc.get("asset")
        if not isinstance(asset, dict) or not str(asset.get("version", "")).startswith("2"):
            raise DocumentError("not glTF 2.0 (asset.version is missing or not 2.x)")
        unsupported = sorted(set(self.doc.get("extensionsRequired", [])) - SUPPORTED_REQUIRED)
        if unsupported:
            raise DocumentError(f"requires extension {', '.join(unsupported)}, which gazelink does not support")
        self.buffers: list[bytes] = []
        for i, buf in enumerate(self.doc.get("buffers", [])):
            uri = buf.get("uri")
            if uri is None:
                if i != 0 or blob is None:
                    raise DocumentError(f"buffer {i} has no uri and no binary chunk")
                self.buffers.append(blob)
            else:
                self.buffers.append(_uri_bytes(uri, path.parent, f"buffer {i}"))
            if len(self.buffers[-1]) < buf.get("byteLength", 0):
                raise DocumentError(f"buffer {i} is shorter than its byteLength")
        self.nodes: list[dict[str, Any]] = self.doc.get("nodes", [])
        self.meshes: list[dict[str, Any]] = self.doc.get("meshes", [])
        check_structure(self.doc)

    def item(self, kind: str, index: Any, what: str) -> dict[str, Any]:
        items = self.doc.get(kind, [])
        if not isinstance(index, int) or not 0 <= index < len(items):
            raise DocumentError(f"{what} names {kind[:-1]} {index!r}, but the file has {len(items)} {kind}")
        return items[index]

    def _view_bytes(self, view_index: int, what: str) -> tuple[bytes, int | None, int]:
        view = self.item("bufferViews", view_index, what)
        self.item("buffers", view.get("buffer"), f"bufferView {view_index}")
        buf = self.buffers[view["buffer"]]
        start = _natural(view.get("byteOffset", 0), f"bufferView {view_index}'s byteOffset")
        length = _natural(view.get("byteLength"), f"bufferView {view_index}'s byteLength")
        stride = view.get("byteStride")
        if stride is not None:
            stride = _natural(stride, f"bufferView {view_index}'s byteStride")
        if start + length > len(buf):
            raise DocumentError(f"bufferView {view_index} runs past the end of buffer {view['buffer']}")
        return buf[start:start + length], stride, view_index

    def _read(self, view_index: int, offset: int, count: int, dtype: type, width: int, what: str) -> np.ndarray:
        data, stride, _ = self._view_bytes(view_index, what)
        itemsize = np.dtype(dtype).itemsize * width
        stride = stride or itemsize
        if not isinstance(offset, int) or isinstance(offset, bool) or offset < 0:
            raise DocumentError(f"{what} has a bad offset {offset!r} into bufferView {view_index}")
        end = offset + stride * (count - 1) + itemsize
        if count <= 0 or end > len(data):
            raise DocumentError(f"{what} runs past the end of bufferView {view_index}")
        raw = np.frombuffer(data, np.uint8, end - offset, offset)
        rows = np.lib.stride_tricks.as_strided(raw, (count, itemsize), (stride, 1))
        return np.ascontiguousarray(rows).view(dtype).reshape(count, width)

    def accessor(self, index: Any, what: str = "a primitive") -> np.ndarray:
        """Accessor `index` as (count, width): float64 for floats and normalized integers, int64
        otherwise (indices, joints)."""
        acc = self.item("accessors", index, what)
        what = f"accessor {index}"
        width, dtype = _WIDTH.get(acc.get("type")), _DTYPE.get(acc.get("componentType"))
        count = acc.get("count", 0)
        if width is None or dtype is None or not isinstance(count, int) or count <= 0:
            raise DocumentError(f"{what} has an unsupported type or no elements")
        if acc.get("bufferView") is not None:
            out = self._read(acc["bufferView"], acc.get("byteOffset", 0), count, dtype, width, what).copy()
        else:
            out = np.zeros((count, width), dtype)
        sparse = acc.get("sparse")
        if sparse:
            n = _natural(sparse.get("count", 0), f"{what}'s sparse count") if isinstance(sparse, dict) else 0
            ind, val = sparse.get("indices", {}), sparse.get("values", {})
            idx_type = _DTYPE.get(ind.get("componentType"))
            if idx_type is None or n <= 0:
                raise DocumentError(f"{what} has bad sparse indices")
            idx = self._read(ind.get("bufferView"), ind.get("byteOffset", 0), n, idx_type, 1, what).reshape(-1)
            if idx.max() >= count:
                raise DocumentError(f"{what}: a sparse index is past its {count} elements")
            out[idx.astype(np.int64)] = self._read(val.get("bufferView"), val.get("byteOffset", 0), n, dtype, width,
                                                   what)
        if issubclass(dtype, np.floating):
            return out.astype(np.float64)
        if acc.get("normalized"):
            return np.maximum(out / np.iinfo(dtype).max, -1.0)
        return out.astype(np.int64)

    def image_bytes(self, index: Any, what: str) -> bytes:
        image = self.item("images", index, what)
        if image.get("bufferView") is not None:
            return self._view_bytes(image["bufferView"], f"image {index}")[0]
        if image.get("uri"):
            return _uri_bytes(image["uri"], self.path.parent, f"image {index}")
        raise DocumentError(f"image {index} has neither a bufferView nor a uri")

    def world_matrices(self) -> dict[int, np.ndarray]:
        """Each node of the default scene (all root nodes without scenes) -> its 4x4 world matrix."""
        scenes = self.doc.get("scenes") or []
        if scenes:
            roots = self.item("scenes", self.doc.get("scene", 0), "the document's scene").get("nodes", [])
        else:
            children = {c for n in self.nodes for c in n.get("children", [])}
            roots = [i for i in range(len(self.nodes)) if i not in children]
        out: dict[int, np.ndarray] = {}
        stack = [(self._node_index(i, "a scene"), np.eye(4)) for i in roots]
        while stack:
            i, parent = stack.pop()
            if i in out:
                raise DocumentError(f"node {i} appears twice in the scene graph")
            out[i] = parent @ node_matrix(self.nodes[i])
            stack += [(self._node_index(c, f"node {i}'s children"), out[i]) for c in self.nodes[i].get("children", [])]
        return out

    def _node_index(self, index: Any, what: str) -> int:
        self.item("nodes", index, what)
        return int(index)

    def descendants(self, index: int) -> set[int]:
        out, stack = set(), [index]
        while stack:
            i = stack.pop()
            if i not in out:
                out.add(i)
                stack += self.nodes[i].get("children", [])
        return out


def check_structure(doc: dict[str, Any]) -> None:
    """Every index a scene, node or mesh holds points at something, and the nodes form trees
    (glTF 2.0, 3.5.2), so that no later traversal can fail on an index or loop."""
    def items(kind: str) -> list[Any]:
        value = doc.get(kind, [])
        if not isinstance(value, list) or not all(isinstance(x, dict) for x in value):
            raise DocumentError(f"{kind} is not a list of objects")
        return value

    nodes, meshes, materials = items("nodes"), items("meshes"), items("materials")

    def index(value: Any, count: int, what: str) -> int:
        if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < count:
            raise DocumentError(f"{what} {value!r} is out of range (the file has {count})")
        return value

    parent: dict[int, int] = {}
    for i, node in enumerate(nodes):
        if node.get("mesh") is not None:
            index(node["mesh"], len(meshes), f"node {i}'s mesh")
        children = node.get("children", [])
        if not isinstance(children, list):
            raise DocumentError(f"node {i}'s children is not a list")
        for c in children:
            index(c, len(nodes), f"node {i}'s child")
            if c in parent or c == i:
                raise DocumentError(f"node {c} has more than one parent (nodes must form trees)")
            parent[c] = i
    for i in range(len(nodes)):  # a chain of parents that comes back is a cycle
        seen, j = {i}, i
        while j in parent:
            j = parent[j]
            if j in seen:
                raise DocumentError(f"node {i} is its own ancestor (nodes must form trees)")
            seen.add(j)
    for m, mesh in enumerate(meshes):
        extras = mesh.get("extras")
        names = extras.get("targetNames", []) if isinstance(extras, dict) else []
        if (extras is not None and not isinstance(extras, dict)) or not isinstance(names, list) \
                or not all(isinstance(n, str) for n in names):
            raise DocumentError(f"mesh {m}: extras.targetNames is not a list of names")
        prims = mesh.get("primitives", [])
        if not isinstance(prims, list) or not all(isinstance(x, dict) for x in prims):
            raise DocumentError(f"mesh {m}: primitives is not a list of objects")
        for prim in prims:
            if prim.get("material") is not None:
                index(prim["material"], len(materials), f"mesh {m}'s material")
    for k, sc in enumerate(items("scenes")):
        for n in sc.get("nodes", []) if isinstance(sc.get("nodes", []), list) else [None]:
            index(n, len(nodes), f"scene {k}'s node")


def quaternion_matrix(q: list[float]) -> np.ndarray:
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _numbers(value: Any, n: int, what: str) -> np.ndarray:
    """`n` finite numbers from a node's JSON array, or a DocumentError naming `what`."""
    if not isinstance(value, list) or len(value) != n or \
            not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise DocumentError(f"{what} is not {n} numbers")
    out = np.asarray(value, np.float64)
    if not np.all(np.isfinite(out)):
        raise DocumentError(f"{what} holds NaN or infinite values")
    return out


def node_matrix(node: dict[str, Any]) -> np.ndarray:
    if node.get("matrix"):
        return _numbers(node["matrix"], 16, "a node's matrix").reshape(4, 4).T  # glTF is column-major
    m = np.eye(4)
    rotation = _numbers(node.get("rotation", [0.0, 0.0, 0.0, 1.0]), 4, "a node's rotation")
    scale = _numbers(node.get("scale", [1.0, 1.0, 1.0]), 3, "a node's scale")
    m[:3, :3] = quaternion_matrix(list(rotation)) @ np.diag(scale)
    m[:3, 3] = _numbers(node.get("translation", [0.0, 0.0, 0.0]), 3, "a node's translation")
    return m
