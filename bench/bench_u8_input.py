"""Each landmark network's CPU per call on one pinned core: fed the float32 blob
(cv2.dnn.blobFromImage, as before), or fed the uint8 BGR crop with the conversion compiled into its
OpenVINO graph (`load_model(..., u8_range=...)`), and the OpenVINO settings the brief of issue 17
listed (CPU pinning off, denormals flushed), each variant interleaved round by round.

    .venv/bin/python bench/bench_u8_input.py [--rounds 7] [--crops 40] [--cpu N]
        [--out bench/results/u8_input-avx2.json]

The crops are the face (and eye) regions the landmark stage cuts from the moving astronaut clip;
each variant's time covers the crop, the input and the inference, as the landmark stage pays
them. Reported per network and variant: CPU µs per call (median of rounds, and their spread),
the paired ratio to the blob, and the largest output difference from the blob's.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import bench_io  # noqa: E402  (first: it sets the numeric libraries' threads before they load)

HERE, ROOT = bench_io.prepare()

import numpy as np  # noqa: E402

from gazelink import machine  # noqa: E402

#: network file, crop side, input range, precision asked
NETWORKS = (("face_landmark.onnx", 192, (0.0, 1.0), "f32"),
            ("face_landmark_with_attention.onnx", 192, (0.0, 1.0), "f32"),
            ("iris_landmark.int8.onnx", 64, (0.0, 1.0), "int8"),
            ("face_detection_short_range.onnx", 128, (-1.0, 1.0), "f32"))


def regions(frames: list[np.ndarray], eye: bool) -> list[tuple[np.ndarray, object]]:
    """(frame, region) pairs from the landmark stage's own tracking of the clip: the face crop, or
    the subject's right eye's crop."""
    from gazelink.sender.landmarks import RIGHT_EYE_CORNERS, eye_roi, load_landmarker

    lmk = load_landmarker("openvino", precision="f32")
    out, est = [], None
    for frame in frames:
        est = lmk.estimate(frame, est)
        if est.face is not None:
            roi = eye_roi(est.face.landmarks, RIGHT_EYE_CORNERS, lmk.config.eye_roi_scale) if eye else est.face.roi
            out.append((frame, roi))
    return out


def measure(name: str, n: int, value_range: tuple[float, float], precision: str,
            items: list, rounds: int) -> dict:
    """One network's variants timed on `items` ((frame, region) pairs), interleaved."""
    import cv2
    import openvino as ov

    from gazelink.models import registry
    from gazelink.sender.inference import _read, load_model
    from gazelink.sender.landmarks.models import _blob

    path = registry.model_path(name)
    if n == 128:  # the detector: the whole frame letterboxed, as FaceDetector does it
        def cut(frame, _roi, mirror=False, n=n):
            canvas = np.zeros((n, n, 3), np.uint8)
            small = cv2.resize(frame, (n, n * 3 // 4), interpolation=cv2.INTER_AREA)
            canvas[n // 8:n // 8 + small.shape[0]] = small
            return canvas
    else:
        def cut(frame, roi, mirror=False, n=n):
            return roi.crop(frame, n, mirror)
    pairs = n == 64  # the iris model: both eyes as one batch of two, as the landmark stage runs it
    models = {"blob": load_model(path, "openvino", precision=precision, pairs=pairs),
              "blob, ENABLE_CPU_PINNING off": None, "blob, CPU_DENORMALS_OPTIMIZATION": None,
              "uint8 in the graph": load_model(path, "openvino", precision=precision, u8_range=value_range,
                                               pairs=pairs)}
    core = ov.Core()
    base = {"INFERENCE_NUM_THREADS": 1, "NUM_STREAMS": 1, "PERFORMANCE_HINT": "LATENCY",
            "INFERENCE_PRECISION_HINT": "f32"}
    flagged = {k: core.compile_model(_read(core, path, 2 if pairs else 1, None), "CPU", {**base, **extra})
               .create_infer_request()
               for k, extra in (("blob, ENABLE_CPU_PINNING off", {"ENABLE_CPU_PINNING": False}),
                                ("blob, CPU_DENORMALS_OPTIMIZATION", {"CPU_DENORMALS_OPTIMIZATION": True}))}

    def runner(variant: str):
        if variant in flagged:
            request = flagged[variant]

            def run_flagged(frame, roi):
                # as OpenVinoModel runs it: the request's own tensors, not infer()'s dict
                data = _blob(cut(frame, roi), *value_range)
                if pairs:
                    data = np.concatenate([data, _blob(cut(frame, roi, True), *value_range)])
                request.set_input_tensor(ov.Tensor(data, shared_memory=True))
                request.infer()
                return tuple(request.get_output_tensor(i).data.copy()
                             for i in range(len(request.model_outputs)))
            return run_flagged
        model = models[variant]
        assert model is not None

        def feed(frame, roi, mirror=False):
            crop = cut(frame, roi, mirror)
            return crop[None] if model.input_dtype == np.uint8 else _blob(crop, *value_range)
        if pairs:  # the eye and its mirrored crop, as the two eyes' crops
            def run_pair(frame, roi):
                both = model.run_many([feed(frame, roi), feed(frame, roi, True)])
                return tuple(np.concatenate([eye[i].ravel() for eye in both]) for i in range(len(both[0])))
            return run_pair
        return lambda frame, roi: model(feed(frame, roi))

    runs = {v: runner(v) for v in models}
    want = [runs["blob"](f, r) for f, r in items[:10]]
    diffs = {}
    for v, run in runs.items():
        got = [run(f, r) for f, r in items[:10]]
        diffs[v] = max(float(np.max(np.abs(a.ravel() - b.ravel()))) for x, y in zip(got, want, strict=True)
                       for a, b in zip(x, y, strict=True))
    times: dict[str, list[float]] = {v: [] for v in runs}
    for _ in range(rounds):
        for v, run in runs.items():
            t0 = time.process_time_ns()
            for f, r in items:
                run(f, r)
            times[v].append((time.process_time_ns() - t0) / len(items) / 1e3)
    blob = np.asarray(times["blob"])
    rows = {}
    for v in runs:
        t = np.asarray(times[v])
        rows[v] = {"cpu_us_per_call_median": round(float(np.median(t)), 1),
                   "cpu_us_per_call_range": [round(float(t.min()), 1), round(float(t.max()), 1)],
                   "paired_ratio_to_blob_median": round(float(np.median(t / blob)), 3),
                   "paired_ratio_to_blob_per_round": [round(float(x), 3) for x in t / blob],
                   "max_abs_output_diff_to_blob": diffs[v]}
        row = rows[v]
        print(f"{name:36s} {v:34s} {row['cpu_us_per_call_median']:7.0f} µs  ×{row['paired_ratio_to_blob_median']:.3f}"
              f"  max diff {diffs[v]:.3g}", flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--crops", type=int, default=40)
    ap.add_argument("--cpu", type=int, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/u8_input-avx2.json")
    args = ap.parse_args(argv)
    cpu = bench_io.pin_one_cpu(args.cpu)
    load_start = os.getloadavg()

    import bench_landmarks

    frames = bench_landmarks.make_clip(args.crops)[0]
    face, eye = regions(frames, False), regions(frames, True)
    result: dict = {"machine": machine.describe(), "pinned_cpu": cpu, "rounds": args.rounds, "networks": {}}
    for name, n, value_range, precision in NETWORKS:
        result["networks"][name] = measure(name, n, value_range, precision, eye if n == 64 else face, args.rounds)
    result["load_average_1_5_15_start"] = [round(x, 2) for x in load_start]
    result["load_average_1_5_15_end"] = [round(x, 2) for x in os.getloadavg()]
    bench_io.write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
