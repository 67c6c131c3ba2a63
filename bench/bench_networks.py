"""Each landmark network on its own, every variant interleaved in one run on one pinned CPU: f32 and
int8 files, OpenVINO with its CPU hints, and onnxruntime — time per inference and how far each
variant's outputs land from the f32 model's, on the crops the real pipeline feeds it.

    .venv/bin/python bench/bench_networks.py [--rounds 7] [--calls 60] [--cpu N] [--only TEXT]
        [--candidates DIR] [--out bench/results/networks.json]

The crops come from the f32 landmark stage run over the moving astronaut clip
(bench/bench_landmarks.py; mesh and iris reuse off, so every frame's crops; the detector on every
fourth whole frame). A round runs each variant `--calls` times over those crops; rounds alternate
the variants, and each variant reports the median over rounds of its per-call wall time and of
its process CPU time per call (on a VM shared with other jobs the CPU time is the steadier one:
waiting for the core is not in it). Accuracy against OpenVINO f32 on the same crops, in the crop's
pixels: the face mesh's 468 landmarks (x, y) in its 192-px crop, the iris model's iris centre in
its 64-px crop, the detector's box regressors (128-px letterbox) on its highest-scoring anchor, the
attention mesh's 468 landmarks and two iris centres (on the face mesh's crops). With the attention
mesh and the other two landmark networks measured, it also sets the attention mesh's one pass beside
the face mesh plus two iris runs (f32, and the int8 iris file).
`--candidates DIR` adds DIR's `*.int8.onnx` files as variants (unverified files being tried out);
the shipped ones come from models/registry.py.

The inputs are already static (1×3×n×n in every file), so OpenVINO's reshape to a static shape
has nothing to do.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT))
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from bench_io import pin_one_cpu, write_result  # noqa: E402
import numpy as np  # noqa: E402

NETWORKS = ("face_landmark", "iris_landmark", "face_detection_short_range", "face_landmark_with_attention")
#: the attention mesh takes the face mesh's crops (the same region, size and range)
CROPS_OF = {"face_landmark_with_attention": "face_landmark"}
#: the settings sender.inference gives a one-lane OpenVINO model (the product's)
BASE = {"INFERENCE_NUM_THREADS": 1, "NUM_STREAMS": 1, "INFERENCE_PRECISION_HINT": "f32",
        "PERFORMANCE_HINT": "LATENCY"}
HINTS: dict[str, dict[str, object]] = {
    "": {},
    " +pinning": {"ENABLE_CPU_PINNING": True},
    " +denormals": {"CPU_DENORMALS_OPTIMIZATION": True},
    " no hint": {"PERFORMANCE_HINT": None},
}


@dataclass(frozen=True)
class Variant:
    name: str
    file: Path
    engine: str  # "openvino" or "onnxruntime"
    settings: dict[str, object] = field(default_factory=dict)


def openvino_runner(path: Path, settings: dict[str, object]) -> Callable[[np.ndarray], list[np.ndarray]]:
    import openvino as ov

    merged = {k: v for k, v in {**BASE, **settings}.items() if v is not None}
    compiled = ov.Core().compile_model(str(path), "CPU", merged)
    request = compiled.create_infer_request()
    n = len(compiled.outputs)

    def run(x: np.ndarray) -> list[np.ndarray]:
        # as sender.inference.OpenVinoModel runs it: the request's own tensors
        request.set_input_tensor(ov.Tensor(x, shared_memory=True))
        request.infer()
        return [request.get_output_tensor(i).data.copy() for i in range(n)]

    return run


def onnxruntime_runner(path: Path) -> Callable[[np.ndarray], list[np.ndarray]]:
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    name = session.get_inputs()[0].name
    return lambda x: session.run(None, {name: x})


def variants(network: str, candidates: Path | None) -> list[Variant]:
    from gazelink.models import registry

    f32 = registry.model_path(f"{network}.onnx")
    int8_name = f"{network}.int8.onnx"
    files = [("f32", f32)]
    if int8_name in registry.MODELS:
        files.append(("int8", registry.model_path(int8_name)))
    if candidates is not None and (candidates / int8_name).is_file():
        files.append((f"int8 [{candidates.name}]", candidates / int8_name))
    out = [Variant(f"openvino {label}{hint}", path, "openvino", settings)
           for label, path in files for hint, settings in HINTS.items()]
    out += [Variant(f"onnxruntime {label}", path, "onnxruntime") for label, path in files]
    return out


#: the attention mesh's outputs in graph order (tools/convert_mediapipe.py's names)
ATTENTION_OUTPUTS = ("landmarks", "lips", "eye_contour_image_left", "eye_contour_image_right", "iris_image_left",
                     "iris_image_right", "face_flag")


def key_points(network: str, outputs: list[np.ndarray]) -> np.ndarray:
    """The outputs the accuracy column compares, as (n, 2) crop pixels."""
    if network == "face_landmark":
        return outputs[0].reshape(-1, 3)[:, :2]
    if network == "face_landmark_with_attention":  # the mesh's 468 points, then both iris centres
        by_name = dict(zip(ATTENTION_OUTPUTS, outputs, strict=True))
        return np.concatenate([by_name["landmarks"].reshape(-1, 3)[:, :2],
                               by_name["iris_image_left"].reshape(-1, 2)[:1],
                               by_name["iris_image_right"].reshape(-1, 2)[:1]])
    if network == "iris_landmark":
        return outputs[1].reshape(-1, 3)[:1, :2]
    best = int(np.argmax(outputs[1].reshape(-1)))
    return outputs[0].reshape(-1, 16)[best, :4].reshape(2, 2)


def measure(network: str, crops: np.ndarray, chosen: list[Variant], rounds: int, calls: int) -> list[dict]:
    inputs = [np.ascontiguousarray(c[None], np.float32) for c in crops]
    runners = {v.name: (openvino_runner(v.file, v.settings) if v.engine == "openvino"
                        else onnxruntime_runner(v.file)) for v in chosen}
    reference = [key_points(network, runners[chosen[0].name](x)) for x in inputs]
    errors = {}
    for v in chosen:
        d = np.concatenate([np.linalg.norm(key_points(network, runners[v.name](x)) - r, axis=1)
                            for x, r in zip(inputs, reference, strict=True)])
        errors[v.name] = {"median_px": round(float(np.median(d)), 4), "p99_px": round(float(np.percentile(d, 99)), 4),
                          "max_px": round(float(d.max()), 4)}
    wall: dict[str, list[float]] = {v.name: [] for v in chosen}
    cpu: dict[str, list[float]] = {v.name: [] for v in chosen}
    for r in range(rounds):
        for v in (chosen if r % 2 == 0 else chosen[::-1]):  # alternate the order: no variant always first
            run = runners[v.name]
            picked = [inputs[(r * calls + i) % len(inputs)] for i in range(calls)]
            c0, t0 = time.process_time_ns(), time.perf_counter_ns()
            for x in picked:
                run(x)
            wall[v.name].append((time.perf_counter_ns() - t0) / calls / 1e6)
            cpu[v.name].append((time.process_time_ns() - c0) / calls / 1e6)
    rows = []
    for v in chosen:
        rows.append({"network": network, "variant": v.name, "file": v.file.name, "engine": v.engine,
                     "settings": {**BASE, **v.settings} if v.engine == "openvino" else {"intra_op_num_threads": 1},
                     "wall_ms_median": round(float(np.median(wall[v.name])), 3),
                     "wall_ms_min": round(float(np.min(wall[v.name])), 3),
                     "cpu_ms_median": round(float(np.median(cpu[v.name])), 3),
                     "cpu_ms_min": round(float(np.min(cpu[v.name])), 3),
                     "vs_f32_px": errors[v.name]})
    base = rows[0]["cpu_ms_median"]
    for row in rows:
        row["cpu_ratio_vs_openvino_f32"] = round(row["cpu_ms_median"] / base, 3)
    return rows


def one_pass_vs_two_models(rows: list[dict]) -> list[dict]:
    """The attention mesh's one pass beside the face mesh plus the iris model twice (both eyes),
    OpenVINO f32 and the shipped int8 iris file, from the medians above; empty unless all ran."""
    cpu = {(r["network"], r["variant"]): r["cpu_ms_median"] for r in rows}
    out = []
    attention = cpu.get(("face_landmark_with_attention", "openvino f32"))
    for label in ("f32", "int8"):
        mesh, iris = cpu.get(("face_landmark", "openvino f32")), cpu.get(("iris_landmark", f"openvino {label}"))
        if attention is None or mesh is None or iris is None:
            continue
        two = mesh + 2 * iris
        out.append({"what": f"mesh f32 + 2 × iris {label}", "cpu_ms": round(two, 3)})
        out.append({"what": f"attention f32 one pass (×{attention / two:.2f} of mesh f32 + 2 × iris {label})",
                    "cpu_ms": round(attention, 3)})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--calls", type=int, default=60, help="inferences per variant per round")
    ap.add_argument("--frames", type=int, default=120, help="astronaut clip frames the crops come from")
    ap.add_argument("--cpu", type=int, default=None, help="CPU to pin to (default: the last)")
    ap.add_argument("--only", default=None, help="only variants whose name contains this")
    ap.add_argument("--networks", default=",".join(NETWORKS))
    ap.add_argument("--candidates", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/networks.json")
    args = ap.parse_args(argv)
    if args.rounds < 1 or args.calls < 1 or args.frames < 8:
        ap.error("--rounds ≥ 1, --calls ≥ 1, --frames ≥ 8")
    networks = [n for n in args.networks.split(",") if n]
    if any(n not in NETWORKS for n in networks):
        ap.error(f"--networks: a comma-separated list of {', '.join(NETWORKS)}")
    cpu = pin_one_cpu(args.cpu)
    import cv2
    import openvino
    import onnxruntime

    import bench_landmarks
    import quantize_models

    from gazelink import machine

    cv2.setNumThreads(1)
    frames, _ = bench_landmarks.make_clip(args.frames)
    crops = quantize_models.collect(frames)
    load_before = os.getloadavg()
    rows = []
    for network in networks:
        chosen = [v for v in variants(network, args.candidates)
                  if v.name == "openvino f32" or not args.only or args.only in v.name]
        rows += measure(network, crops[CROPS_OF.get(network, network)], chosen, args.rounds, args.calls)
        for row in rows[-len(chosen):]:
            e = row["vs_f32_px"]
            print(f"{network:27} {row['variant']:34} cpu {row['cpu_ms_median']:6.3f} ms "
                  f"(×{row['cpu_ratio_vs_openvino_f32']:.2f})  wall {row['wall_ms_median']:6.3f} ms  "
                  f"vs f32 median {e['median_px']:.3f} px, p99 {e['p99_px']:.3f} px", flush=True)
    one_pass = one_pass_vs_two_models(rows)
    for line in one_pass:
        print(line["what"], f"cpu {line['cpu_ms']:.3f} ms", flush=True)
    result = {"what": "each landmark network alone on the real pipeline's crops (moving astronaut clip), "
                      "one thread pinned to one CPU, variants interleaved; medians over rounds",
              "machine": machine.describe(), "pinned_cpu": cpu, "rounds": args.rounds, "calls": args.calls,
              "crops": {k: int(len(v)) for k, v in crops.items()},
              "load_average_1_5_15": {"before": [round(x, 2) for x in load_before],
                                      "after": [round(x, 2) for x in os.getloadavg()]},
              "versions": {"openvino": openvino.__version__, "onnxruntime": onnxruntime.__version__},
              "results": rows, "one_pass_vs_mesh_and_two_irises": one_pass}
    write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
