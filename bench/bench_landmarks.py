"""Landmark-stage speed on one core: face mesh + two irises per frame while tracking, on a
640×480 clip made from skimage.data.astronaut() moving a little (in memory, lossless).

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_landmarks.py [--frames 300] [--repeats 3]
        [--cpu N] [--only NAME] [--out bench/results/landmarks.json]

The process is pinned to one CPU and every engine runs one thread. For each lever (onnxruntime
graph-optimisation level, OpenVINO f32/bf16 when installed, iris off, mesh reuse on) it prints the
per-frame p50/p99 and fps of the tracking pipeline, the time inside each model, and the
detector-only re-acquisition time (detector on a whole 640×480 frame, preprocessing and decoding
included), and how far the tracked iris centres sit from where the clip's known motion puts them.
Mesh reuse (LandmarkConfig.mesh_reuse, off by default) skips the face mesh while the face's pixels
have not moved: the share of frames it skipped is reported on the moving clip and on a still one
(the photo held still, new sensor noise every frame), with the still clip's p50/p99 and fps.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

W, H = 640, 480
# iris centres in astronaut() (tests/sender/test_landmarks.py, checked on the overlay)
IRISES = np.array([[203.3, 100.7], [246.2, 102.9]])


def make_clip(n: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """`n` BGR 640×480 frames: the photo at 0.9× drifting ±25 px, rolling ±6°, scaling ±4 %
    (a 4 s cycle at 30 fps), and each frame's image→frame affine (for the truth)."""
    from skimage import data

    photo = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR)
    frames, transforms = [], []
    for i in range(n):
        t = i / 30.0
        phase = 2 * math.pi * t / 4.0
        scale = 0.9 * (1 + 0.04 * math.sin(1.3 * phase))
        m = cv2.getRotationMatrix2D((224.0, 120.0), 6 * math.sin(phase), scale)
        m[:, 2] += (320 - 224 + 25 * math.sin(phase), 150 - 120 + 8 * math.cos(0.7 * phase))
        frames.append(cv2.warpAffine(photo, m, (W, H), flags=cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=(90, 90, 90)))
        transforms.append(m)
    return frames, transforms


def make_still_clip(n: int) -> list[np.ndarray]:
    """`n` BGR 640×480 frames of the photo held still at the moving clip's rest placement, each
    with new Gaussian sensor noise (σ 2 levels)."""
    frames, transforms = make_clip(1)
    rng = np.random.default_rng(5)
    return [np.clip(frames[0] + rng.normal(0, 2.0, frames[0].shape), 0, 255).astype(np.uint8)
            for _ in range(n)]


class Timed:
    """Wraps an InferenceModel and adds up the time spent inside it."""

    def __init__(self, model) -> None:
        self.model = model
        self.backend = model.backend
        self.input_shape = model.input_shape
        self.ns: list[int] = []

    def __call__(self, x: np.ndarray):
        t0 = time.perf_counter_ns()
        out = self.model(x)
        self.ns.append(time.perf_counter_ns() - t0)
        return out


@dataclass(frozen=True)
class Lever:
    name: str
    backend: str
    optimization: str = "all"
    precision: str = "f32"
    iris: bool = True
    mesh_reuse: bool = False


def percentiles(ns: Sequence[int]) -> dict[str, float]:
    ms = np.asarray(ns) / 1e6
    return {"p50_ms": round(float(np.percentile(ms, 50)), 3),
            "p99_ms": round(float(np.percentile(ms, 99)), 3),
            "mean_ms": round(float(ms.mean()), 3),
            "fps": round(float(1000.0 / ms.mean()), 1)}


def measure(lever: Lever, frames: list[np.ndarray], transforms: list[np.ndarray],
            passes: int, still: list[np.ndarray]) -> dict:
    from gazelink.models import registry
    from gazelink.sender.inference import load_model
    from gazelink.sender.landmarks import (
        FaceDetector,
        FaceMesh,
        IrisModel,
        LandmarkConfig,
        Landmarker,
        Stage,
    )

    def load(name: str) -> Timed:
        return Timed(load_model(registry.model_path(name), lever.backend,
                                optimization=lever.optimization, precision=lever.precision))

    config = LandmarkConfig(iris=lever.iris, mesh_reuse=lever.mesh_reuse)
    det, mesh, iris = (load(registry.FACE_DETECTOR), load(registry.FACE_LANDMARKS),
                       load(registry.IRIS_LANDMARKS))
    lmk = Landmarker(FaceDetector(det, config), FaceMesh(mesh), IrisModel(iris), config)

    est = None
    for f in frames[:30]:  # warm-up; also acquires the face
        est = lmk.estimate(f, est)
    for t in (det, mesh, iris):
        t.ns.clear()
    per_frame, stages, errors = [], {"detect": 0, "track": 0, "lost": 0, "mesh_reused": 0}, []
    for _ in range(passes):
        for f, m in zip(frames, transforms, strict=True):
            t0 = time.perf_counter_ns()
            est = lmk.estimate(f, est)
            per_frame.append(time.perf_counter_ns() - t0)
            stages["lost" if est.face is None else est.stage.value] += 1
            stages["mesh_reused"] += est.face is not None and est.face.mesh_reused
            if est.face is not None and est.stage is Stage.TRACK and lever.iris:
                truth = IRISES @ m[:, :2].T + m[:, 2]
                got = np.array([est.face.right_eye.iris_center, est.face.left_eye.iris_center])
                errors.extend(np.linalg.norm(got - truth, axis=1))
    inside = {"detector": sum(det.ns), "face_mesh": sum(mesh.ns), "iris": sum(iris.ns)}
    calls = {"face_mesh": len(mesh.ns), "iris": len(iris.ns)}
    still_frames, still_reused, est = [], 0, None
    for f in still[:10]:  # acquire and settle
        est = lmk.estimate(f, est)
    for _ in range(passes):
        for f in still:
            t0 = time.perf_counter_ns()
            est = lmk.estimate(f, est)
            still_frames.append(time.perf_counter_ns() - t0)
            still_reused += est.face is not None and est.face.mesh_reused
    # re-acquisition: the detector alone on whole frames, then a full detect frame
    det_only, reacquire = [], []
    for f in frames[::3]:
        t0 = time.perf_counter_ns()
        lmk.detector.detect(f)
        det_only.append(time.perf_counter_ns() - t0)
        t0 = time.perf_counter_ns()
        lmk.estimate(f, None)
        reacquire.append(time.perf_counter_ns() - t0)
    n = len(per_frame)
    models_ms = {"face_mesh": round(inside["face_mesh"] / calls["face_mesh"] / 1e6, 3)
                 if calls["face_mesh"] else 0.0,
                 "iris_per_eye": round(inside["iris"] / calls["iris"] / 1e6, 3)
                 if calls["iris"] else 0.0}
    return {
        "lever": lever.name, "backend": lever.backend, "optimization": lever.optimization,
        "precision": lever.precision, "iris": lever.iris, "mesh_reuse": lever.mesh_reuse, "frames": n,
        "tracking": percentiles(per_frame),
        "mesh_reused_share": round(stages["mesh_reused"] / n, 3),
        "still_clip": {"tracking": percentiles(still_frames),
                       "mesh_reused_share": round(still_reused / len(still_frames), 3)},
        "model_ms_mean": models_ms,
        "outside_models_ms_mean": round((sum(per_frame) - sum(inside.values())) / n / 1e6, 3),
        "detector_only": percentiles(det_only),
        "reacquire_frame": percentiles(reacquire),
        "stages": stages,
        "iris_error_px": ({"p50": round(float(np.percentile(errors, 50)), 2),
                           "p99": round(float(np.percentile(errors, 99)), 2)} if errors else None),
    }


def levers(available: Sequence[str]) -> list[Lever]:
    out = [Lever(f"onnxruntime opt={level}", "onnxruntime", optimization=level)
           for level in ("disable", "basic", "extended", "all")]
    out.append(Lever("onnxruntime opt=all, no iris", "onnxruntime", iris=False))
    out.append(Lever("onnxruntime opt=all, mesh reuse", "onnxruntime", mesh_reuse=True))
    if "openvino" in available:
        out += [Lever("openvino f32", "openvino"),
                Lever("openvino f32, mesh reuse", "openvino", mesh_reuse=True),
                Lever("openvino bf16", "openvino", precision="bf16"),
                Lever("openvino bf16, mesh reuse", "openvino", precision="bf16", mesh_reuse=True),
                Lever("openvino f32, no iris", "openvino", iris=False)]
    return out


def table(rows: list[dict], out: Callable[[str], None] = print) -> None:
    out(f"{'lever':36} {'p50 ms':>7} {'p99 ms':>7} {'fps':>6} {'mesh':>6} {'iris/eye':>8} "
        f"{'other':>6} {'detect':>7} {'reacq':>6} {'iris err p50/p99 px':>20} {'reused':>6} "
        f"{'| still: p50':>12} {'p99':>6} {'fps':>5} {'reused':>6}")
    for r in rows:
        t, mm, err, st = r["tracking"], r["model_ms_mean"], r["iris_error_px"], r["still_clip"]
        e = f"{err['p50']:.2f}/{err['p99']:.2f}" if err else "-"
        out(f"{r['lever']:36} {t['p50_ms']:7.2f} {t['p99_ms']:7.2f} {t['fps']:6.0f} "
            f"{mm['face_mesh']:6.2f} {mm['iris_per_eye']:8.2f} {r['outside_models_ms_mean']:6.2f} "
            f"{r['detector_only']['p50_ms']:7.2f} {r['reacquire_frame']['p50_ms']:6.2f} {e:>20} "
            f"{r['mesh_reused_share']:6.0%} {st['tracking']['p50_ms']:12.2f} {st['tracking']['p99_ms']:6.2f} "
            f"{st['tracking']['fps']:5.0f} {st['mesh_reused_share']:6.0%}")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--passes", type=int, default=1, help="passes over the clip per run")
    ap.add_argument("--repeats", type=int, default=3,
                    help="runs of every lever, interleaved; each lever keeps its lowest-p50 run "
                         "(other processes on a shared machine only ever add time)")
    ap.add_argument("--cpu", type=int, default=None, help="CPU to pin to (default: the last)")
    ap.add_argument("--only", default=None, help="run only levers whose name contains this")
    ap.add_argument("--out", type=Path, default=Path("bench/results/landmarks.json"))
    args = ap.parse_args(argv)

    cpu = args.cpu if args.cpu is not None else max(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    cv2.setNumThreads(1)

    import onnxruntime

    from gazelink.sender import inference

    available = inference.available_backends()
    frames, transforms = make_clip(args.frames)
    still = make_still_clip(args.frames)
    chosen = [lv for lv in levers(available) if not args.only or args.only in lv.name]
    best: dict[str, dict] = {}
    for r in range(args.repeats):
        for lever in chosen:
            row = measure(lever, frames, transforms, args.passes, still)
            row["load_average_1min"] = round(os.getloadavg()[0], 2)
            kept = best.get(lever.name)
            if kept is None or row["tracking"]["p50_ms"] < kept["tracking"]["p50_ms"]:
                best[lever.name] = row
            print(f"run {r + 1}/{args.repeats}: {lever.name}: "
                  f"p50 {row['tracking']['p50_ms']:.2f} ms", flush=True)
    rows = [best[lv.name] for lv in chosen]
    versions = {"onnxruntime": onnxruntime.__version__, "opencv": cv2.__version__}
    if "openvino" in available:
        import openvino

        versions["openvino"] = openvino.__version__
    cpu_name = next((line.split(":", 1)[1].strip() for line in
                     Path("/proc/cpuinfo").read_text().splitlines()
                     if line.startswith("model name")), platform.processor())
    result = {"what": "landmark stage, tracking mode (face mesh + 2 irises), 640x480 clip "
                      "from skimage.data.astronaut(), one thread pinned to one CPU; still_clip: "
                      "the photo held still with new sensor noise each frame",
              "machine": f"{cpu_name}, {os.cpu_count()} CPUs, pinned to CPU {cpu}",
              "repeats": args.repeats, "clip_frames": args.frames,
              "versions": versions, "default_backend": inference.resolve_backend("auto"),
              "results": rows}
    print()
    table(rows)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
