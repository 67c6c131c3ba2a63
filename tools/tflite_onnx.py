"""Developer tool (never run at run time): our own TFLite → ONNX translation for MediaPipe's attention
face mesh (`face_landmark_with_attention.tflite`), which the generic converter cannot take: fp16
weights behind DEQUANTIZE ops and three MediaPipe custom ops. Used by tools/convert_mediapipe.py.

Only the operators that model holds are translated; any other raises NotImplementedError (so a
changed model fails loudly instead of converting wrongly). Activations that TFLite keeps NHWC are
NCHW here (the input too, as for the other shipped models); the outputs are flattened to 1×K.

The custom ops, rebuilt from standard ONNX ops (semantics of MediaPipe's v2 kernels):

- `Landmarks2TransformMatrix`: from the coarse mesh, the 4×4 affine that maps a 16×16 grid onto a
  region (the lips, an eye) of the 48×48 feature map: rotated so the line through two landmarks is
  level, centred and sized on the box of a landmark subset in that rotated frame, times `scale`.
  The rotation's cosine and sine come from the normalised landmark difference (no atan2 needed).
- `TransformTensorBilinear`: that region resampled bilinearly (GridSample, align_corners, with
  the kernel's rule that a sample point outside the map is 0, not a blend with the border).
- `TransformLandmarks`: the region's landmarks mapped back through the affine (MatMul + Add).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

OPSET = 16  # GridSample

# tflite BuiltinOperator codes used by the model
_ADD, _CONV, _DWCONV, _DEQUANTIZE, _MAXPOOL, _MUL, _RESHAPE, _PAD, _PRELU, _SLICE, _CUSTOM = (
    0, 3, 4, 6, 17, 18, 22, 34, 54, 45, 32)
_DTYPES = {0: np.float32, 1: np.float16, 2: np.int32, 4: np.int64}


@dataclass
class _Tensor:
    name: str
    shape: tuple[int, ...]
    data: np.ndarray | None  # constants only


class _Builder:
    """The ONNX graph under construction: nodes, initializers, fresh names."""

    def __init__(self) -> None:
        from onnx import helper

        self.helper = helper
        self.nodes: list = []
        self.inits: list = []
        self._n = 0

    def fresh(self, hint: str) -> str:
        self._n += 1
        return f"{hint}__{self._n}"

    def const(self, value: np.ndarray, hint: str = "c") -> str:
        from onnx import numpy_helper

        name = self.fresh(hint)
        self.inits.append(numpy_helper.from_array(np.asarray(value), name))
        return name

    def op(self, kind: str, inputs: list[str], hint: str, out: str | None = None, **attrs) -> str:
        out = out or self.fresh(hint)
        self.nodes.append(self.helper.make_node(kind, inputs, [out], name=out, **attrs))
        return out


def _same_pads(size: int, k: int, stride: int) -> tuple[int, int]:
    """TensorFlow's SAME padding along one axis: (before, after), the odd pixel after."""
    out = -(-size // stride)
    total = max((out - 1) * stride + k - size, 0)
    return total // 2, total - total // 2


def _options(op, cls):
    import tflite

    o = getattr(tflite, cls)()
    table = op.BuiltinOptions()
    o.Init(table.Bytes, table.Pos)
    return o


def _no_activation(o) -> None:
    if o.FusedActivationFunction() != 0:
        raise NotImplementedError("fused activations are not translated (the model has none)")


def _landmarks_to_matrix(b: _Builder, lm: str, p: dict, out: str) -> None:
    """Landmarks2TransformMatrix v2: lm (1, N, 3) → (1, 4, 4)."""
    xy = b.op("Slice", [lm, b.const(np.array([0], np.int64)), b.const(np.array([2], np.int64)),
                        b.const(np.array([2], np.int64))], "xy")  # (1, N, 2)
    pair = b.op("Gather", [xy, b.const(np.array([p["left_rotation_idx"], p["right_rotation_idx"]], np.int64))],
                "pair", axis=1)  # (1, 2, 2)
    d = b.op("Sub", [b.op("Gather", [pair, b.const(np.array(1, np.int64))], "r", axis=1),
                     b.op("Gather", [pair, b.const(np.array(0, np.int64))], "l", axis=1)], "d")  # (1, 2)
    n2 = b.op("ReduceSum", [b.op("Mul", [d, d], "dd"), b.const(np.array([1], np.int64))], "n2", keepdims=1)
    unit = b.op("Div", [d, b.op("Sqrt", [n2], "n")], "u")  # (cos θ, sin θ)
    # rotation r = target − θ: (cos r, sin r) = (cos θ, sin θ) @ [[cos t, sin t], [sin t, −cos t]]
    t = float(p["target_rotation_radians"])
    cs = b.op("MatMul", [unit, b.const(np.array([[np.cos(t), np.sin(t)], [np.sin(t), -np.cos(t)]],
                                                np.float32))], "cs")  # (1, 2)
    c = b.op("Slice", [cs, b.const(np.array([0], np.int64)), b.const(np.array([1], np.int64)),
                       b.const(np.array([1], np.int64))], "c")  # (1, 1)
    s = b.op("Slice", [cs, b.const(np.array([1], np.int64)), b.const(np.array([2], np.int64)),
                       b.const(np.array([1], np.int64))], "s")
    neg_s = b.op("Neg", [s], "ns")
    # row vectors times M rotate by r: (x, y) → (c x − s y, s x + c y); times Mᵀ rotate back
    m = b.op("Reshape", [b.op("Concat", [c, s, neg_s, c], "m4", axis=1), b.const(np.array([1, 2, 2], np.int64))], "m")
    mt = b.op("Transpose", [m], "mt", perm=[0, 2, 1])
    subset = b.op("Gather", [xy, b.const(np.array(p["subset_idxs"], np.int64))], "subset", axis=1)  # (1, K, 2)
    rotated = b.op("MatMul", [subset, m], "rot")
    hi = b.op("ReduceMax", [rotated], "hi", axes=[1], keepdims=1)  # (1, 1, 2)
    lo = b.op("ReduceMin", [rotated], "lo", axes=[1], keepdims=1)
    size = b.op("Sub", [hi, lo], "size")
    mid = b.op("Mul", [b.op("Add", [hi, lo], "hl"), b.const(np.array(0.5, np.float32))], "mid")
    centre = b.op("MatMul", [mid, mt], "centre")  # (1, 1, 2)
    ow, oh = float(p["output_width"]), float(p["output_height"])
    scale = b.op("Mul", [size, b.const(np.array([p["scale_x"] / ow, p["scale_y"] / oh], np.float32))],
                 "scale")  # (1, 1, 2): (sx, sy)
    # A = R(−r) diag(sx, sy) = [[c sx, s sy], [−s sx, c sy]] = M with its columns scaled
    a = b.op("Mul", [m, scale], "a")  # (1, 2, 2)
    a_t = b.op("Transpose", [a], "at", perm=[0, 2, 1])
    shift = b.op("MatMul", [b.const(np.array([[[-ow / 2, -oh / 2]]], np.float32)), a_t], "shift")  # (A·s)ᵀ
    trans = b.op("Add", [centre, shift], "trans")  # (1, 1, 2)
    top = b.op("Concat", [a, b.const(np.zeros((1, 2, 1), np.float32)),
                          b.op("Transpose", [trans], "tcol", perm=[0, 2, 1])], "top", axis=2)  # (1, 2, 4)
    b.op("Concat", [top, b.const(np.array([[[0, 0, 1, 0], [0, 0, 0, 1]]], np.float32))], "mat", out=out, axis=1)


def _transform_tensor(b: _Builder, x: str, shape_nhwc: tuple[int, ...], mat: str, p: dict, out: str) -> None:
    """TransformTensorBilinear v2: x (1, C, H, W) sampled on an output grid through mat (1, 4, 4)."""
    _, h, w, _ = shape_nhwc
    oh, ow = int(p["output_height"]), int(p["output_width"])
    gy, gx = np.mgrid[0:oh, 0:ow].astype(np.float32)
    # the kernel's align-corners correction: sample at T·(o + ½) − ½
    grid = np.stack([gx.ravel() + 0.5, gy.ravel() + 0.5, np.zeros(oh * ow), np.ones(oh * ow)], 1)
    rows = b.op("Slice", [mat, b.const(np.array([0], np.int64)), b.const(np.array([2], np.int64)),
                          b.const(np.array([1], np.int64))], "rows")  # (1, 2, 4)
    tc = b.op("MatMul", [b.const(grid[None].astype(np.float32)), b.op("Transpose", [rows], "rt", perm=[0, 2, 1])],
              "tc")  # (1, oh·ow, 2) in source pixels, +½ still to remove
    norm = b.op("Add", [b.op("Mul", [tc, b.const(np.array([2 / (w - 1), 2 / (h - 1)], np.float32))], "tcs"),
                        b.const(np.array([-1 - 1 / (w - 1), -1 - 1 / (h - 1)], np.float32))], "norm")
    g = b.op("Reshape", [norm, b.const(np.array([1, oh, ow, 2], np.int64))], "grid")
    sampled = b.op("GridSample", [x, g], "gs", mode="bilinear", padding_mode="zeros", align_corners=1)
    # the kernel gives 0 for a point outside the map (GridSample would blend it with the border)
    inside = b.op("Cast", [b.op("LessOrEqual", [b.op("Abs", [g], "ag"), b.const(np.array(1.0, np.float32))],
                                "le")], "in", to=1)
    mask = b.op("Reshape", [b.op("ReduceMin", [inside], "inm", axes=[3], keepdims=0),
                            b.const(np.array([1, 1, oh, ow], np.int64))], "mask")
    b.op("Mul", [sampled, mask], "tt", out=out)


def _transform_landmarks(b: _Builder, pts: str, mat: str, out: str) -> None:
    """TransformLandmarks v2: pts (1, N, 2) through mat's 2×2 and translation."""
    lin = b.op("Slice", [mat, b.const(np.array([0, 0], np.int64)), b.const(np.array([2, 2], np.int64)),
                         b.const(np.array([1, 2], np.int64))], "lin")  # (1, 2, 2)
    tr = b.op("Slice", [mat, b.const(np.array([0, 3], np.int64)), b.const(np.array([2, 4], np.int64)),
                        b.const(np.array([1, 2], np.int64))], "tr")  # (1, 2, 1)
    moved = b.op("MatMul", [pts, b.op("Transpose", [lin], "lt", perm=[0, 2, 1])], "mv")
    b.op("Add", [moved, b.op("Transpose", [tr], "trr", perm=[0, 2, 1])], "tl", out=out)


def translate(tflite_file: Path, rename: dict[str, str], producer: str):
    """The ONNX ModelProto for `tflite_file`: input NCHW float32, outputs (1, K), named per `rename`
    (TFLite output name → ONNX name; the others keep theirs)."""
    import flatbuffers.flexbuffers as flex
    import onnx
    import tflite
    from onnx import TensorProto, helper

    model = tflite.Model.GetRootAsModel(tflite_file.read_bytes(), 0)
    graph = model.Subgraphs(0)
    tensors = []
    for i in range(graph.TensorsLength()):
        t = graph.Tensors(i)
        buf = model.Buffers(t.Buffer())
        data = None
        if buf.DataLength():
            data = np.frombuffer(buf.DataAsNumpy().tobytes(), _DTYPES[t.Type()]).reshape(t.ShapeAsNumpy())
        tensors.append(_Tensor(t.Name().decode(), tuple(int(d) for d in t.ShapeAsNumpy()), data))
    b = _Builder()
    consts: dict[int, np.ndarray] = {i: t.data for i, t in enumerate(tensors) if t.data is not None}

    graph_outputs = {graph.Outputs(j) for j in range(graph.OutputsLength())}

    def name(i: int) -> str:
        # a graph output's own name goes to its flattened copy at the end
        return tensors[i].name + ("__raw" if i in graph_outputs else "")

    def act(i: int) -> str:
        if i in consts:
            raise NotImplementedError(f"constant {name(i)} where an activation was expected")
        return name(i)

    for k in range(graph.OperatorsLength()):
        op = graph.Operators(k)
        code = model.OperatorCodes(op.OpcodeIndex())
        kind = max(code.BuiltinCode(), code.DeprecatedBuiltinCode())
        ins = [op.Inputs(j) for j in range(op.InputsLength())]
        out = op.Outputs(0)
        o_name = name(out)
        if kind == _DEQUANTIZE:
            consts[out] = consts[ins[0]].astype(np.float32)  # fp16 weights: folded to f32
        elif kind in (_CONV, _DWCONV):
            o = _options(op, "Conv2DOptions" if kind == _CONV else "DepthwiseConv2DOptions")
            _no_activation(o)
            if o.DilationHFactor() != 1 or o.DilationWFactor() != 1:
                raise NotImplementedError("dilated convolutions")
            weights = consts[ins[1]]  # OHWI (conv) or 1HWC (depthwise)
            _, kh, kw, _ = weights.shape
            _, h, w, cin = tensors[ins[0]].shape
            if kind == _CONV:
                wt, group = weights.transpose(0, 3, 1, 2), 1
            else:
                if o.DepthMultiplier() != 1:
                    raise NotImplementedError("depth multiplier other than 1")
                wt, group = weights.transpose(3, 0, 1, 2), cin
            if o.Padding() == 0:  # SAME
                (t0, t1), (l0, l1) = _same_pads(h, kh, o.StrideH()), _same_pads(w, kw, o.StrideW())
            else:
                t0 = t1 = l0 = l1 = 0
            inputs = [act(ins[0]), b.const(np.ascontiguousarray(wt), o_name + "_w")]
            if len(ins) > 2 and ins[2] >= 0:
                inputs.append(b.const(consts[ins[2]], o_name + "_b"))
            b.op("Conv", inputs, "conv", out=o_name, kernel_shape=[kh, kw], strides=[o.StrideH(), o.StrideW()],
                 pads=[t0, l0, t1, l1], group=group)
        elif kind == _MAXPOOL:
            o = _options(op, "Pool2DOptions")
            _no_activation(o)
            if o.Padding() != 1:
                raise NotImplementedError("SAME max pooling")
            b.op("MaxPool", [act(ins[0])], "pool", out=o_name, kernel_shape=[o.FilterHeight(), o.FilterWidth()],
                 strides=[o.StrideH(), o.StrideW()])
        elif kind == _PRELU:
            alpha = consts[ins[1]]
            if len(tensors[ins[0]].shape) != 4 or alpha.shape[:-1] not in ((), (1,), (1, 1)):
                raise NotImplementedError("PReLU other than per channel of a 4-D tensor")
            b.op("PRelu", [act(ins[0]), b.const(alpha.reshape(-1, 1, 1), o_name + "_a")], "prelu", out=o_name)
        elif kind == _ADD:
            _no_activation(_options(op, "AddOptions"))
            b.op("Add", [act(ins[0]), act(ins[1])], "add", out=o_name)
        elif kind == _MUL:
            _no_activation(_options(op, "MulOptions"))
            if len(tensors[ins[0]].shape) == 4 or ins[1] not in consts:
                raise NotImplementedError("MUL other than a (≤3-D) tensor by a constant")
            b.op("Mul", [act(ins[0]), b.const(consts[ins[1]], o_name + "_k")], "mul", out=o_name)
        elif kind == _PAD:
            pads = consts[ins[1]].astype(np.int64)  # NHWC (before, after) per axis
            if len(pads) != 4:
                raise NotImplementedError("PAD of a tensor other than 4-D")
            nchw = pads[[0, 3, 1, 2]]
            b.op("Pad", [act(ins[0]), b.const(np.concatenate([nchw[:, 0], nchw[:, 1]]))], "pad", out=o_name)
        elif kind == _RESHAPE:
            src = tensors[ins[0]].shape
            if len(src) == 4 and src[1:3] != (1, 1):
                raise NotImplementedError("RESHAPE of a 4-D tensor with a spatial extent (layout)")
            dst = tensors[out].shape
            if len(dst) == 4:  # (1, 1, 1, K) NHWC is (1, K, 1, 1) here
                dst = (dst[0], dst[3], dst[1], dst[2])
            b.op("Reshape", [act(ins[0]), b.const(np.array(dst, np.int64))], "reshape", out=o_name)
        elif kind == _SLICE:
            begin, end, strides = (consts[i] for i in ins[1:4])
            if begin.any() or tuple(end) != tensors[ins[0]].shape or (strides != 1).any():
                raise NotImplementedError("STRIDED_SLICE other than the whole tensor")
            b.op("Identity", [act(ins[0])], "id", out=o_name)
        elif kind == _CUSTOM:
            custom = code.CustomCode().decode()
            params = flex.Loads(bytes(op.CustomOptionsAsNumpy())) if op.CustomOptionsLength() else {}
            if code.Version() != 2:
                raise NotImplementedError(f"{custom} version {code.Version()} (only v2 is translated)")
            if custom == "Landmarks2TransformMatrix":
                _landmarks_to_matrix(b, act(ins[0]), params, o_name)
            elif custom == "TransformTensorBilinear":
                _transform_tensor(b, act(ins[0]), tensors[ins[0]].shape, act(ins[1]), params, o_name)
            elif custom == "TransformLandmarks":
                _transform_landmarks(b, act(ins[0]), act(ins[1]), o_name)
            else:
                raise NotImplementedError(f"custom op {custom}")
        else:
            raise NotImplementedError(f"TFLite builtin operator {kind}")

    inp = graph.Inputs(0)
    n, h, w, c = tensors[inp].shape
    outputs = []
    for j in range(graph.OutputsLength()):
        i = graph.Outputs(j)
        flat = rename.get(tensors[i].name, tensors[i].name)
        b.op("Reshape", [name(i), b.const(np.array([1, -1], np.int64))], "flat", out=flat)
        outputs.append(helper.make_tensor_value_info(flat, TensorProto.FLOAT, [1, int(np.prod(tensors[i].shape))]))
    onnx_graph = helper.make_graph(b.nodes, "face_landmark_with_attention",
                                   [helper.make_tensor_value_info(name(inp), TensorProto.FLOAT, [n, c, h, w])],
                                   outputs, b.inits)
    result = helper.make_model(onnx_graph, opset_imports=[helper.make_opsetid("", OPSET)],
                               producer_name=producer)
    result.ir_version = 8
    onnx.checker.check_model(result, full_check=True)
    return result
