"""One small interface over the inference engines that run the landmark models.

`load_model(path)` gives a callable `InferenceModel`: a float32 NCHW batch in, the model's
outputs (in the graph's output order) out. Two backends sit behind it:

- "onnxruntime": always installed; CPU provider, one intra-op thread, sequential execution,
  full graph optimisation ("all": constant folding, fusions and the NCHWc layout transform).
- "openvino": used when the optional `openvino` package is installed. It reads the same .onnx
  files and runs these depthwise-heavy mobile nets about 2.4x faster on one core here
  (bench/bench_landmarks.py), so "auto" prefers it.

Precision: onnxruntime runs float32. OpenVINO takes `precision`: "f32" (the default), "bf16",
or "auto" (bf16 where the CPU computes it natively — AVX-512 BF16 or AMX — else f32). On this
project's machines bf16 makes the tracking pipeline ~1.6x faster but moves the iris centres by
0.07 px median, 0.18 px p99 at a 17 px eye width (≈0.6° / 1.5° of gaze), so it is opt-in.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from typing import Protocol

import numpy as np

BACKENDS = ("onnxruntime", "openvino")
ORT_LEVELS = ("disable", "basic", "extended", "all")
PRECISIONS = ("auto", "f32", "bf16")


class InferenceModel(Protocol):
    backend: str
    precision: str  # "f32" or "bf16": what it actually computes in
    input_shape: tuple[int, ...]

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        """Run on one float32 batch shaped like `input_shape`; outputs in graph order."""


def available_backends() -> tuple[str, ...]:
    """The backends installed here, onnxruntime first."""
    have_ov = importlib.util.find_spec("openvino") is not None
    return ("onnxruntime", "openvino") if have_ov else ("onnxruntime",)


def resolve_backend(backend: str) -> str:
    """"auto" → the fastest installed backend (openvino if present); a named one is checked."""
    if backend == "auto":
        return "openvino" if "openvino" in available_backends() else "onnxruntime"
    if backend not in BACKENDS:
        raise ValueError(f"unknown inference backend {backend!r}; choose auto, "
                         + ", ".join(BACKENDS))
    if backend not in available_backends():
        raise ValueError(f"inference backend {backend!r} is not installed "
                         "(pip install openvino, or use onnxruntime)")
    return backend


class OrtModel:
    """onnxruntime, CPU execution provider."""

    backend = "onnxruntime"
    precision = "f32"

    def __init__(self, path: Path, threads: int = 1, optimization: str = "all") -> None:
        import onnxruntime as ort

        if optimization not in ORT_LEVELS:
            raise ValueError(f"optimization must be one of {', '.join(ORT_LEVELS)}")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.graph_optimization_level = {
            "disable": ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
            "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
            "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
            "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
        }[optimization]
        self._session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        inp = self._session.get_inputs()[0]
        self._input = inp.name
        self.input_shape = tuple(int(d) for d in inp.shape)

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        return tuple(self._session.run(None, {self._input: x}))


class OpenVinoModel:
    """OpenVINO CPU plugin, latency mode: one stream, `threads` inference threads."""

    backend = "openvino"

    def __init__(self, path: Path, threads: int = 1, precision: str = "f32") -> None:
        import openvino as ov

        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}")
        core = ov.Core()
        if precision == "auto":
            native = "BF16" in core.get_property("CPU", "OPTIMIZATION_CAPABILITIES")
            precision = "bf16" if native else "f32"
        self.precision = precision
        compiled = core.compile_model(str(path), "CPU", {
            "INFERENCE_NUM_THREADS": threads,
            "NUM_STREAMS": 1,
            "PERFORMANCE_HINT": "LATENCY",
            # always explicit: left alone, OpenVINO picks bf16 by itself on BF16 CPUs
            "INFERENCE_PRECISION_HINT": precision,
        })
        self._request = compiled.create_infer_request()
        self._outputs = list(compiled.outputs)
        self.input_shape = tuple(int(d) for d in compiled.inputs[0].get_shape())

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        result = self._request.infer({0: x}, share_inputs=True)  # outputs are copies
        return tuple(result[o] for o in self._outputs)


def load_model(path: Path, backend: str = "auto", *, threads: int = 1,
               optimization: str = "all", precision: str = "f32") -> InferenceModel:
    """Load an .onnx file for inference. `optimization` applies to onnxruntime, `precision`
    to OpenVINO (onnxruntime always runs float32, so "f32" and "auto" are what it takes)."""
    chosen = resolve_backend(backend)
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}")
    if chosen == "openvino":
        return OpenVinoModel(path, threads, precision)
    if precision == "bf16":
        raise ValueError("onnxruntime runs these models in f32 only (bf16 needs openvino)")
    return OrtModel(path, threads, optimization)


def parallel_threads(limit: int = 2) -> int:
    """Threads for a model that splits well across cores (the iris model: 2 threads run both
    eyes in ~half the time here), at most `limit` and at most the CPUs this process may use."""
    return max(1, min(limit, len(os.sched_getaffinity(0))))
