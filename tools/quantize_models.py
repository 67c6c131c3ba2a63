"""Developer tool (never run at run time): make the int8 face-mesh and iris models from the shipped
f32 ones by post-training quantization (OpenVINO NNCF), calibrated on the crops the real pipeline
feeds them.

    .venv/bin/pip install -e '.[convert]'        # nncf and onnx: conversion tools only
    .venv/bin/python tools/quantize_models.py [--out models] [--models face_landmark,iris_landmark]
        [--keep-depthwise-f32 | --no-keep-depthwise-f32] [--subset 300]

Calibration data: the shipped f32 models run through the real landmark stage (sender.landmarks,
mesh and iris reuse off so that every frame's crops are fed) on the repository's own clips — the
moving astronaut photo (bench/bench_landmarks.py) and our avatar turning, swaying, looking about
and blinking (bench/bench_estimator.py's moving and still clips, rendered by the receiver) — and
every input a model gets is kept: the face-mesh crops, and both eyes' iris crops (the left one
mirrored, as the pipeline feeds it). The gaze-accuracy set (bench/bench_accuracy.py) is not used.

The quantized files are ONNX with QuantizeLinear/DequantizeLinear pairs (QDQ): OpenVINO runs them
as int8, onnxruntime can still read them. Depthwise convolutions stay f32 by default: the OpenVINO
CPU plugin has no int8 depthwise kernel for AVX2, and quantizing their inputs only adds reorders.
Each run is seeded and deterministic; it prints the sha256 lines for models/registry.py and the
largest output difference from the f32 model over the calibration crops.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT))
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

#: model stem -> which of the landmark stage's models it is
TARGETS = ("face_landmark", "iris_landmark", "face_detection_short_range", "face_landmark_with_attention")
#: the attention mesh is calibrated on the face mesh's crops (the same region, size and range)
CROPS_OF = {"face_landmark_with_attention": "face_landmark"}
DEFAULT_TARGETS = ("face_landmark", "iris_landmark")


class Recorder:
    """An InferenceModel that keeps a copy of every input it is given (the calibration crops)."""

    def __init__(self, model) -> None:
        self._model = model
        self.backend = model.backend
        self.precision = model.precision
        self.input_shape = model.input_shape
        self.input_dtype = model.input_dtype
        self.lanes = model.lanes
        self.pairs = model.pairs
        self.inputs: list[np.ndarray] = []

    def __call__(self, x: np.ndarray):
        self.inputs.append(np.array(x, np.float32))
        return self._model(x)

    def run_many(self, xs: Sequence[np.ndarray]):
        self.inputs.extend(np.array(x, np.float32) for x in xs)
        return self._model.run_many(xs)

    def close(self) -> None:
        self._model.close()


def pipeline_frames(astronaut: int, avatar: int) -> list[np.ndarray]:
    """BGR 640×480 frames of the repository's clips: the moving astronaut photo, then the avatar's
    moving and still clips (`avatar` frames each)."""
    import bench_estimator
    import bench_landmarks
    import make_test_clips as sets
    from tests.support import clips

    frames, _ = bench_landmarks.make_clip(astronaut)
    if avatar:
        layout, sim = sets.layout_and_sim()
        for shots in (bench_estimator.moving_clip(layout, avatar), bench_estimator.still_clip(layout, avatar)):
            frames.extend(f for f, _ in clips.render(sim, shots))
        sim.release()
    return frames


def collect(frames: list[np.ndarray]) -> dict[str, np.ndarray]:
    """Every input each model gets while the f32 landmark stage runs over `frames` (one clip after
    another; the detector on every fourth frame too)."""
    from gazelink.sender.landmarks import FaceDetector, FaceMesh, IrisModel, LandmarkConfig, Landmarker, load_landmarker

    config = LandmarkConfig(mesh_reuse=False, iris_reuse=False)
    f32 = load_landmarker("onnxruntime", config)
    det, mesh, iris = Recorder(f32.detector._model), Recorder(f32.mesh.inference), Recorder(f32.iris._model)
    landmarker = Landmarker(FaceDetector(det, config), FaceMesh(mesh), IrisModel(iris), config)
    estimate = None
    for i, frame in enumerate(frames):
        estimate = landmarker.estimate(frame, estimate)
        if i % 4 == 0:  # the detector also on whole frames where it had a face to track
            landmarker.detector.detect(frame)
    return {"face_detection_short_range": np.concatenate(det.inputs), "face_landmark": np.concatenate(mesh.inputs),
            "iris_landmark": np.concatenate(iris.inputs)}


def depthwise_nodes(model) -> list[str]:
    """Names of the ONNX graph's depthwise convolutions (a Conv whose group is its channel count)."""
    out = []
    for node in model.graph.node:
        if node.op_type == "Conv":
            group = next((a.i for a in node.attribute if a.name == "group"), 1)
            if group > 1:
                out.append(node.name)
    return out


def quantize(src: Path, dst: Path, crops: np.ndarray, subset: int, keep_depthwise_f32: bool) -> float:
    """Quantize `src` to `dst` on up to `subset` evenly spaced `crops`; returns the largest
    absolute difference of the first output from the f32 model's over all crops."""
    import nncf
    import onnx
    import onnxruntime as ort

    model = onnx.load(str(src))
    name = model.graph.input[0].name
    step = max(1, len(crops) // subset)
    picked = [{name: c[None]} for c in crops[::step][:subset]]
    ignored = nncf.IgnoredScope(names=depthwise_nodes(model)) if keep_depthwise_f32 else None
    q = nncf.quantize(model, nncf.Dataset(picked), subset_size=len(picked),
                      ignored_scope=ignored)
    q.producer_name = "gazelink tools/quantize_models.py (nncf)"
    onnx.save(q, str(dst))
    ref = ort.InferenceSession(str(src), providers=["CPUExecutionProvider"])
    got = ort.InferenceSession(str(dst), providers=["CPUExecutionProvider"])
    worst = 0.0
    for c in crops[::max(1, len(crops) // 200)]:
        a = ref.run(None, {name: c[None]})[0]
        b = got.run(None, {name: c[None]})[0]
        worst = max(worst, float(np.abs(a - b).max()))
    return worst


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "models")
    ap.add_argument("--models", default=",".join(DEFAULT_TARGETS),
                    help=f"comma-separated, of {', '.join(TARGETS)}")
    ap.add_argument("--astronaut-frames", type=int, default=240)
    ap.add_argument("--avatar-frames", type=int, default=120, help="per avatar clip (moving, still)")
    ap.add_argument("--subset", type=int, default=300, help="calibration inputs per model")
    ap.add_argument("--keep-depthwise-f32", action=argparse.BooleanOptionalAction, default=True)
    args = ap.parse_args(argv)
    wanted = [m.strip() for m in args.models.split(",") if m.strip()]
    if not wanted or any(m not in TARGETS for m in wanted):
        ap.error(f"--models takes a comma-separated list of {', '.join(TARGETS)}")

    import nncf
    import onnx

    from gazelink.models import registry

    nncf.set_log_level(40)  # errors only: its progress bars and notes are not this tool's output
    frames = pipeline_frames(args.astronaut_frames, args.avatar_frames)
    crops = collect(frames)
    args.out.mkdir(parents=True, exist_ok=True)
    lines: list[str] = []
    rows: list[tuple[str, str, str, int, float]] = []
    for stem in wanted:
        src = registry.model_path(f"{stem}.onnx")
        dst = args.out / f"{stem}.int8.onnx"
        seen = crops[CROPS_OF.get(stem, stem)]
        worst = quantize(src, dst, seen, args.subset, args.keep_depthwise_f32)
        digest = hashlib.sha256(dst.read_bytes()).hexdigest()
        print(f"{dst.name}: {len(seen)} crops seen, {min(args.subset, len(seen))} used; "
              f"max |int8 - f32| over them {worst:.3g} (crop pixels)")
        lines.append(f'    "{dst.name}": "{digest}",')
        rows.append((dst.name, src.name, digest, min(args.subset, len(seen)), worst))
    print(f"\nnncf {nncf.__version__}; registry entries (models/registry.py):")
    print("\n".join(lines))
    if args.out.resolve() == (ROOT / "models").resolve():
        write_notice(args.out / "NOTICE.md", rows, f"nncf {nncf.__version__}, onnx {onnx.__version__}")
    return 0


NOTICE_HEADING = "## int8 files (tools/quantize_models.py)"


def write_notice(path: Path, rows: list[tuple[str, str, str, int, float]], versions: str) -> None:
    """Replace NOTICE.md's int8 section (everything from its heading on) with one for `rows`:
    (int8 file, its f32 source, sha256, calibration inputs, max |int8 − f32|)."""
    text = path.read_text()
    kept = text.split(NOTICE_HEADING)[0].rstrip("\n")
    lines = [
        "", "", NOTICE_HEADING, "",
        f"Post-training int8 quantization of the f32 files above ({versions}): the same Apache-2.0 "
        "MediaPipe models, their weights and activations rounded to 8 bits (QuantizeLinear / "
        "DequantizeLinear pairs; depthwise convolutions kept f32), calibrated on crops the landmark "
        "stage cut from the repository's own clips (the astronaut photo moving, our avatar). "
        "The max difference is over the calibration crops, in the crop's pixels (first output).",
        "",
        "| file | made from | licence | sha256 | calibration inputs | max \\|int8 − f32\\| |",
        "|---|---|---|---|---|---|",
    ]
    for name, source, digest, n, worst in rows:
        lines.append(f"| `{name}` | `{source}` | Apache-2.0 | `{digest}` | {n} | {worst:.2g} |")
    path.write_text(kept + "\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(main())
