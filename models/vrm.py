"""What a glTF file says about its face: eyes, blinks and how the eyes turn.

Read from the document's JSON only (no geometry), in this order:
- **VRM 1.0** (`extensions.VRMC_vrm`): humanoid `leftEye`/`rightEye`, preset expressions
  `blink`/`blinkLeft`/`blinkRight` and `lookUp`/`lookDown`/`lookLeft`/`lookRight` with their
  `morphTargetBinds` (node, target index, weight 0..1), `lookAt` of type bone or expression with
  its four range maps. Faces +z.
- **VRM 0.x** (`extensions.VRM`): humanoid bones, `blendShapeMaster` groups (presets `blink`,
  `blink_l`, `blink_r`, `lookup`, …) whose binds name a *mesh* (every node drawing it) and weigh
  0..100, `firstPerson` lookAt of type `Bone` or `BlendShape` with its degree maps (their Hermite `curve`
  evaluated as UniVRM does). Faces −z.
- **ARKit-style** morph targets (`eyeBlinkLeft/Right`, `eyeLook{In,Out,Up,Down}{Left,Right}`) in
  `mesh.extras.targetNames`, eyes as nodes by common names (and our own `Blink_L`/`Blink_R`).

The result is a `FaceSpec`: which morph target of which node feeds which of our slots, and with
what weight. Slots: 0/1 close the left/right lid; 2 + 4·eye + k turn that eye (k: up, down,
left, right — left is the avatar's own left, +x of the head frame).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

LID_SLOTS = 2
GAZE_DIRECTIONS = ("up", "down", "left", "right")
GAZE_SLOTS = 2 * len(GAZE_DIRECTIONS)
ALL_SLOTS = LID_SLOTS + GAZE_SLOTS

LEFT_EYE_NAMES = ("LeftEye", "Eye_L", "eye_L", "eye.L", "leftEye", "Left_Eye", "J_Adj_L_FaceEye")
RIGHT_EYE_NAMES = ("RightEye", "Eye_R", "eye_R", "eye.R", "rightEye", "Right_Eye", "J_Adj_R_FaceEye")
BLINK_NAMES = (
    ("Blink_L", "eyeBlinkLeft", "EyeBlink_L", "EyeBlinkLeft", "blink_l", "Blink_Left", "eyeBlink_L"),
    ("Blink_R", "eyeBlinkRight", "EyeBlink_R", "EyeBlinkRight", "blink_r", "Blink_Right", "eyeBlink_R"),
)
#: ARKit's eye-look targets per (eye, direction): the left eye's "out" is toward the avatar's left.
ARKIT_LOOK = {
    (0, "up"): "eyeLookUpLeft", (0, "down"): "eyeLookDownLeft",
    (0, "left"): "eyeLookOutLeft", (0, "right"): "eyeLookInLeft",
    (1, "up"): "eyeLookUpRight", (1, "down"): "eyeLookDownRight",
    (1, "left"): "eyeLookInRight", (1, "right"): "eyeLookOutRight",
}
#: How far an ARKit eye-look target at weight 1 turns the eye when the file does not say.
ARKIT_LOOK_DEG = 30.0
#: Both-eye blinks are split between the lids by the side of the face a vertex is on.
BOTH = -1


def gaze_slot(eye: int, direction: str) -> int:
    return LID_SLOTS + len(GAZE_DIRECTIONS) * eye + GAZE_DIRECTIONS.index(direction)


class FaceError(ValueError):
    """The file does not describe a face gazelink can animate (the message names what is missing)."""


@dataclass(frozen=True)
class Bind:
    """Morph target `target` of node `node`, at `weight` (0..1), feeds slot `slot` (BOTH: a
    both-eye blink, split between the lid slots by side)."""

    node: int
    target: int
    weight: float
    slot: int


def hermite_curve(keys: tuple[float, ...], x: float) -> float:
    """A VRM 0.x degree map's `curve` at `x`: keyframes (time, value, inTangent, outTangent)…,
    read as Unity's AnimationCurve reads them (UniVRM builds one from the array): a cubic
    Hermite segment between neighbouring keys, the slope leaving a key its outTangent and the
    slope arriving at the next its inTangent (both per unit of time); before the first key its
    value, after the last the last value. An infinite tangent holds the segment at its first
    value (Unity's stepped key). No keys: 0."""
    frames = sorted((keys[i:i + 4] for i in range(0, len(keys) - len(keys) % 4, 4)), key=lambda k: k[0])
    if not frames:
        return 0.0
    if x <= frames[0][0]:
        return frames[0][1]
    for (t0, v0, _, out0), (t1, v1, in1, _) in zip(frames[:-1], frames[1:], strict=True):
        if x > t1:
            continue
        dt = t1 - t0
        if x == t1 or dt <= 0.0:
            return v1
        if not (math.isfinite(out0) and math.isfinite(in1)):
            return v0
        t = (x - t0) / dt
        t2, t3 = t * t, t * t * t
        return ((2 * t3 - 3 * t2 + 1) * v0 + (t3 - 2 * t2 + t) * out0 * dt
                + (-2 * t3 + 3 * t2) * v1 + (t3 - t2) * in1 * dt)
    return frames[-1][1]


@dataclass(frozen=True)
class RangeMap:
    """An angle up to `input_deg` maps to `output` (degrees of bone turn, or an expression
    weight 0..1): along a line, or along a VRM 0.x `curve` from (0, 0) to (1, 1) scaled by
    `input_deg` and `output` (UniVRM's CurveMapper); beyond `input_deg`, as at `input_deg`."""

    input_deg: float = 90.0
    output: float = 90.0
    curve: tuple[float, ...] | None = None  # keyframes (time, value, inTangent, outTangent)…; None: a line

    def map(self, angle_deg: float) -> float:
        if self.input_deg <= 0:
            return 0.0  # no input range: UniVRM maps everything to 0 (vrm-c/UniVRM#2452)
        x = min(abs(angle_deg), self.input_deg) / self.input_deg
        return (x if self.curve is None else hermite_curve(self.curve, x)) * self.output

    @functools.cached_property
    def limit(self) -> float:
        """The furthest the map reaches over its input range (a bone eye's turn limit): the
        output for a line; for a curve, its highest point (a curve may rise past its end)."""
        if self.curve is None or self.input_deg <= 0:
            return self.output if self.input_deg > 0 else 0.0
        xs = np.linspace(0.0, 1.0, 513)
        return max(0.0, max(hermite_curve(self.curve, float(x)) for x in xs) * self.output)


@dataclass(frozen=True)
class LookAt:
    kind: str  # "bone" (the eye bones turn) or "expression" (morph weights)
    horizontal_inner: RangeMap = RangeMap()
    horizontal_outer: RangeMap = RangeMap()
    vertical_down: RangeMap = RangeMap()
    vertical_up: RangeMap = RangeMap()
    per_eye: bool = True  # expression weights per eye (ARKit), or one look for both (VRM)


@dataclass(frozen=True)
class FaceSpec:
    source: str  # "VRM 0.x", "VRM 1.0", "glTF"
    facing: float  # +1: the face looks along +z; -1: along -z (VRM 0.x)
    eye_nodes: tuple[int | None, int | None]
    binds: tuple[Bind, ...]
    look_at: LookAt
    notes: tuple[str, ...] = field(default=())

    def blinks(self, side: int) -> list[Bind]:
        return [b for b in self.binds if b.slot in (side, BOTH)]


def _node_named(doc: dict[str, Any], names: tuple[str, ...]) -> int | None:
    nodes = doc.get("nodes", [])
    for wanted in names:
        for i, n in enumerate(nodes):
            if n.get("name") == wanted:
                return i
    return None


def _check_node(doc: dict[str, Any], index: Any, what: str) -> int:
    count = len(doc.get("nodes", []))
    if not isinstance(index, int) or not 0 <= index < count:
        raise FaceError(f"{what} names node {index!r}, but the file has nodes 0..{count - 1}")
    return index


def _target_count(doc: dict[str, Any], mesh: int) -> int:
    prims = doc["meshes"][mesh].get("primitives", [])
    return max((len(p.get("targets", [])) for p in prims), default=0)


def _check_target(doc: dict[str, Any], node: int, target: Any, what: str) -> int:
    mesh = doc["nodes"][node].get("mesh")
    if mesh is None:
        raise FaceError(f"{what} binds node {node}, which has no mesh")
    count = _target_count(doc, mesh)
    if not isinstance(target, int) or not 0 <= target < count:
        raise FaceError(f"{what} binds morph target {target!r} of mesh {mesh}, which has {count} targets")
    return target


def _nodes_of_mesh(doc: dict[str, Any], mesh: int) -> list[int]:
    return [i for i, n in enumerate(doc.get("nodes", [])) if n.get("mesh") == mesh]


def _vrm1(doc: dict[str, Any], ext: dict[str, Any]) -> FaceSpec:
    bones = ext.get("humanoid", {}).get("humanBones", {})
    left, right = (_check_node(doc, bones[b]["node"], f"VRMC_vrm humanoid {b}") if b in bones else None
                   for b in ("leftEye", "rightEye"))
    eyes = (left, right)
    preset = ext.get("expressions", {}).get("preset", {})
    binds: list[Bind] = []
    slots = {"blink": BOTH, "blinkLeft": 0, "blinkRight": 1}
    for name, direction in (("lookUp", "up"), ("lookDown", "down"), ("lookLeft", "left"), ("lookRight", "right")):
        slots[name] = gaze_slot(0, direction)
    notes = []
    for name, slot in slots.items():
        expr = preset.get(name) or {}
        for k, bind in enumerate(expr.get("morphTargetBinds", [])):
            what = f"VRMC_vrm expression {name} bind {k}"
            node = _check_node(doc, bind.get("node"), what)
            binds.append(Bind(node, _check_target(doc, node, bind.get("index"), what),
                              float(bind.get("weight", 1.0)), slot))
        if expr.get("isBinary"):
            notes.append(f"expression {name} is binary; gazelink drives it continuously")
    look = ext.get("lookAt", {})
    kind = look.get("type", "bone")
    if kind not in ("bone", "expression"):
        raise FaceError(f"VRMC_vrm lookAt type {kind!r} is neither bone nor expression")

    def rmap(key: str) -> RangeMap:
        m = look.get(key, {})
        scale = float(m.get("outputScale", 10.0 if kind == "bone" else 1.0))
        return RangeMap(float(m.get("inputMaxValue", 90.0)), scale)
    look_at = LookAt(kind, rmap("rangeMapHorizontalInner"), rmap("rangeMapHorizontalOuter"),
                     rmap("rangeMapVerticalDown"), rmap("rangeMapVerticalUp"), per_eye=False)
    overrides = {n: e.get(k) for n, e in preset.items() for k in ("overrideBlink", "overrideLookAt")
                 if e.get(k) not in (None, "none")}
    if overrides:
        notes.append("override rules of " + ", ".join(sorted(overrides)) +
                     " apply only while those expressions play; gazelink drives blinks and gaze alone")
    return FaceSpec("VRM 1.0", 1.0, eyes, tuple(binds), look_at, tuple(notes))


#: The curve UniVRM writes for a straight line (keys (0, 0) and (1, 1), slope 1).
LINEAR_CURVE = (0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.0)


def _curve(value: Any, key: str) -> tuple[float, ...] | None:
    """A degree map's `curve` as numbers (None when the file gives none: a line)."""
    if value is None:
        return None
    what = f"VRM firstPerson {key} curve"
    if not isinstance(value, list) or len(value) % 4 or \
            not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise FaceError(f"{what} is not a list of keyframes (time, value, inTangent, outTangent)")
    keys = tuple(float(v) for v in value)
    if not all(math.isfinite(v) for k in range(0, len(keys), 4) for v in keys[k:k + 2]):
        raise FaceError(f"{what} has a keyframe whose time or value is not finite")
    return keys


def _vrm0(doc: dict[str, Any], ext: dict[str, Any]) -> FaceSpec:
    bones = {b.get("bone"): b.get("node") for b in ext.get("humanoid", {}).get("humanBones", [])}
    left, right = (_check_node(doc, bones[b], f"VRM humanoid {b}") if b in bones else None
                   for b in ("leftEye", "rightEye"))
    eyes = (left, right)
    slots = {"blink": BOTH, "blink_l": 0, "blink_r": 1, "lookup": gaze_slot(0, "up"),
             "lookdown": gaze_slot(0, "down"), "lookleft": gaze_slot(0, "left"), "lookright": gaze_slot(0, "right")}
    binds: list[Bind] = []
    meshes = len(doc.get("meshes", []))
    for group in ext.get("blendShapeMaster", {}).get("blendShapeGroups", []):
        slot = slots.get(str(group.get("presetName", "")).lower())
        if slot is None:
            continue
        for k, bind in enumerate(group.get("binds", [])):
            what = f"VRM blend shape group {group.get('name', group.get('presetName'))!r} bind {k}"
            mesh = bind.get("mesh")
            if not isinstance(mesh, int) or not 0 <= mesh < meshes:
                raise FaceError(f"{what} names mesh {mesh!r}, but the file has meshes 0..{meshes - 1}")
            for node in _nodes_of_mesh(doc, mesh):
                binds.append(Bind(node, _check_target(doc, node, bind.get("index"), what),
                                  float(bind.get("weight", 100.0)) / 100.0, slot))
    fp = ext.get("firstPerson", {})

    def dmap(key: str, default_out: float) -> RangeMap:
        m = fp.get(key, {})
        return RangeMap(float(m.get("xRange", 90.0)), float(m.get("yRange", default_out)), _curve(m.get("curve"), key))

    kind = {"Bone": "bone", "BlendShape": "expression"}.get(fp.get("lookAtTypeName", "Bone"))
    if kind is None:
        raise FaceError(f"VRM firstPerson lookAtTypeName {fp.get('lookAtTypeName')!r} is neither Bone nor BlendShape")
    # VRM 0.x blend-shape maps output 0..1 as yRange; bone maps output degrees
    default_out = 10.0 if kind == "bone" else 1.0
    look_at = LookAt(kind, dmap("lookAtHorizontalInner", default_out), dmap("lookAtHorizontalOuter", default_out),
                     dmap("lookAtVerticalDown", default_out), dmap("lookAtVerticalUp", default_out), per_eye=False)
    notes: tuple[str, ...] = ()
    if kind == "bone" and any(m.curve is not None and m.curve != LINEAR_CURVE for m in
                              (look_at.horizontal_inner, look_at.horizontal_outer, look_at.vertical_down,
                               look_at.vertical_up)):
        notes = ("lookAt curves set how far the eye bones turn at most; gazelink turns them to the true angle "
                 "within that",)
    return FaceSpec("VRM 0.x", -1.0, eyes, tuple(binds), look_at, notes)


def _by_names(doc: dict[str, Any]) -> FaceSpec:
    eyes = (_node_named(doc, LEFT_EYE_NAMES), _node_named(doc, RIGHT_EYE_NAMES))
    binds: list[Bind] = []
    look_slots = {name: gaze_slot(eye, d) for (eye, d), name in ARKIT_LOOK.items()}
    for node, n in enumerate(doc.get("nodes", [])):
        if n.get("mesh") is None:
            continue
        names = (doc["meshes"][n["mesh"]].get("extras") or {}).get("targetNames", [])
        for k, name in enumerate(names):
            slot = next((s for s, aliases in enumerate(BLINK_NAMES) if name in aliases), look_slots.get(name))
            if slot is not None and k < _target_count(doc, n["mesh"]):
                binds.append(Bind(node, k, 1.0, slot))
    expression = any(b.slot >= LID_SLOTS for b in binds)
    arkit = RangeMap(ARKIT_LOOK_DEG, 1.0)
    look_at = LookAt("expression", arkit, arkit, arkit, arkit, per_eye=True) if expression else LookAt("bone")
    return FaceSpec("glTF", 1.0, eyes, tuple(binds), look_at)


def read_face(doc: dict[str, Any]) -> FaceSpec:
    """The face described by a glTF document's JSON (raises FaceError naming what is wrong)."""
    ext = doc.get("extensions") or {}
    if "VRMC_vrm" in ext:
        return _vrm1(doc, ext["VRMC_vrm"])
    if "VRM" in ext:
        return _vrm0(doc, ext["VRM"])
    return _by_names(doc)


def describe_range(look: LookAt) -> str:
    """One line: how far the eyes turn (bone) or how a look angle maps to a weight (expression)."""
    unit = "°" if look.kind == "bone" else ""
    parts = []
    for name, m in (("inner", look.horizontal_inner), ("outer", look.horizontal_outer),
                    ("down", look.vertical_down), ("up", look.vertical_up)):
        shape = "" if m.curve is None or m.curve == LINEAR_CURVE else f" on a curve, at most {m.limit:g}{unit}"
        parts.append(f"{name} {m.input_deg:g}°→{m.output:g}{unit}{shape}")
    return ", ".join(parts)
